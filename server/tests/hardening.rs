//! Issue 10's defects, one test each, against an in-process `aros-server`
//! on loopback with a temporary SQLite file: oversized paths, duplicate
//! agent sessions, reconciliation, forged link traffic, stalled and
//! surplus connections, simulations that hog, auth hygiene, non-JSON
//! errors. Every loop is bounded in count and time; traffic goes only to
//! 127.0.0.1.

#[path = "../../tests/common/mod.rs"]
mod common;

use aros_server::build_app;
use aros_server::http::listener::Limits;
use common::config;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const ADMIN: &str = "aros_op_hardening";

struct Server {
    port: u16,
    dir: std::path::PathBuf,
    /// The database's URL (SQLite file or PostgreSQL).
    db: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

async fn start_with(limits: Limits) -> Server {
    let dir = std::env::temp_dir().join(format!(
        "aros-hard-{}-{}",
        std::process::id(),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = config(&dir, ADMIN);
    let (app, _, state) = build_app(&cfg).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(aros_server::http::listener::serve(listener, app, limits, Some(state.link_runtime.clone()), std::future::pending()));
    Server { port, dir, db: cfg.db }
}

async fn start() -> Server {
    start_with(Limits::default()).await
}

impl Server {
    fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }
    async fn raw(&self, method: &str, path: &str, body: Option<(&str, Vec<u8>)>, auth: Option<&str>) -> (u16, reqwest::header::HeaderMap, String) {
        let mut r = reqwest::Client::new().request(method.parse().unwrap(), self.url(path)).timeout(Duration::from_secs(30));
        if let Some(a) = auth {
            r = r.header("Authorization", a);
        }
        if let Some((ctype, b)) = body {
            r = r.header("Content-Type", ctype).body(b);
        }
        let resp = r.send().await.unwrap();
        let (s, h) = (resp.status().as_u16(), resp.headers().clone());
        (s, h, resp.text().await.unwrap())
    }
    async fn call(&self, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
        let (s, _, t) = self.raw(method, path, body.map(|b| ("application/json", b.to_string().into_bytes())), Some(&format!("Bearer {ADMIN}"))).await;
        (s, serde_json::from_str(&t).unwrap_or(Value::String(t)))
    }
    async fn health_ms(&self) -> u128 {
        let t0 = Instant::now();
        let r = reqwest::Client::new().get(self.url("/api/v1/health")).timeout(Duration::from_secs(20)).send().await;
        assert_eq!(r.map(|r| r.status().as_u16()).unwrap_or(0), 200, "health answers");
        t0.elapsed().as_millis()
    }
    /// Waits (at most 5 s) until the robot's link is `online`.
    async fn wait_online(&self, robot: i64, when: &str) {
        let deadline = Instant::now() + Duration::from_secs(5);
        while self.call("GET", &format!("/api/v1/robots/{robot}"), None).await.1["link"] != "online" {
            assert!(Instant::now() < deadline, "robot {robot} online {when}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    /// Waits (at most 20 s) until the robot passes its readiness checks for `path`.
    async fn wait_ready(&self, robot: i64, path: i64) {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let (_, r) = self.call("GET", &format!("/api/v1/robots/{robot}/readiness?path_id={path}"), None).await;
            if r["ready"] == true {
                return;
            }
            assert!(Instant::now() < deadline, "robot {robot} ready: {r}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    async fn robot(&self, name: &str) -> (i64, String) {
        let (code, r) = self.call("POST", "/api/v1/robots", Some(json!({"name": name}))).await;
        assert_eq!(code, 201, "{r}");
        (r["id"].as_i64().unwrap(), r["token"].as_str().unwrap().to_string())
    }
    async fn short_path(&self) -> i64 {
        let (_, o) = self.call("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": [{"y": 1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}, {"y": -1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}]}))).await;
        let samples: Vec<Value> =
            (0..=250).map(|i| json!({"t": i as f64 * 0.04, "x": i as f64 * 0.02, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0})).collect();
        let (code, p) = self.call("POST", "/api/v1/paths", Some(json!({"name": "10 s straight", "orchard_id": o["id"], "samples": samples}))).await;
        assert_eq!(code, 201, "{p}");
        p["id"].as_i64().unwrap()
    }
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A fake agent speaking protocol v1.
async fn agent(port: u16, token: &str, held: Option<Vec<i64>>) -> Ws {
    let mut ws = connect(port, token).await;
    send_hello(&mut ws, held).await;
    ws
}

/// An agent link that has said nothing yet.
async fn connect(port: u16, token: &str) -> Ws {
    let mut req = format!("ws://127.0.0.1:{port}/api/v1/agent").into_client_request().unwrap();
    req.headers_mut().insert("Authorization", format!("Bearer {token}").parse().unwrap());
    tokio_tungstenite::connect_async(req).await.unwrap().0
}

async fn send_hello(ws: &mut Ws, held: Option<Vec<i64>>) {
    let mut hello = json!({"type": "hello", "protocol": 1, "robot": "fake", "capabilities": {"controllers": ["pd"], "motors": "sim", "time_scale": 1.0}});
    if let Some(h) = held {
        hello["trials"] = json!(h);
    }
    ws.send(Message::Text(hello.to_string().into())).await.unwrap();
}

/// The next text message within `secs`, or None when the link ended or stayed silent.
async fn next_text(ws: &mut Ws, secs: u64) -> Option<Value> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        match tokio::time::timeout(deadline - Instant::now(), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => return serde_json::from_str(&t).ok(),
            Ok(Some(Ok(Message::Close(_)))) | Ok(None) | Ok(Some(Err(_))) => return None,
            Ok(Some(Ok(_))) => continue,
            Err(_) => return None,
        }
    }
    None
}

/// Reads until a message of `kind` (bounded); returns it.
async fn until(ws: &mut Ws, kind: &str, secs: u64) -> Option<Value> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        let v = next_text(ws, secs).await?;
        if v["type"] == kind {
            return Some(v);
        }
    }
    None
}

fn record(t: f64) -> Value {
    json!({"t": t, "truth": {"x": 0.0, "y": 0.0, "theta": 0.0}, "truth_twist": {"v": 0.0, "omega": 0.0},
        "estimate": {"x": 0.0, "y": 0.0, "theta": 0.0}, "reference": {"t": t, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "omega": 0.0},
        "command": {"v": 0.0, "omega": 0.0}, "segment": "straight", "fix": 4, "control_step": false, "status": "ok", "solve_us": 0.0, "iterations": 0, "slip": 0.0})
}

fn telemetry(trial: i64, seqs: impl IntoIterator<Item = u64>) -> Message {
    let samples: Vec<Value> = seqs.into_iter().map(|s| json!({"seq": s, "record": record(s as f64 * 0.04)})).collect();
    Message::Text(json!({"type": "telemetry", "trial_id": trial, "samples": samples}).to_string().into())
}

/// An idle robot's live status, at `progress`.
fn live(progress: f64) -> Value {
    json!({"x": 0.0, "y": 0.0, "theta": 0.0, "fix": 4, "estop": false, "trial_id": null, "progress": progress, "error": [0.0, 0.0, 0.0], "command": [0.0, 0.0], "reference": [0.0, 0.0], "solve_us": 0.0})
}

fn end_report(trial: i64, state: &str, total: u64) -> Message {
    let live = live(1.0);
    Message::Text(
        json!({"type": "status", "live": live, "trial": {"trial_id": trial, "state": state, "total_samples": total, "reason": null}}).to_string().into(),
    )
}

async fn wait_status(s: &Server, trial: i64, secs: u64, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        let (_, t) = s.call("GET", &format!("/api/v1/trials/{trial}"), None).await;
        if pred(&t) || Instant::now() > deadline {
            return t;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Starts a robot trial through REST with a fake agent attached; returns (trial, agent).
async fn robot_trial(s: &Server, token: &str, robot: i64, path: i64) -> (i64, Ws) {
    let mut ws = agent(s.port, token, Some(vec![])).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (code, t) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 201, "{t}");
    let start = until(&mut ws, "start_trial", 5).await.expect("start_trial reaches the agent");
    assert_eq!(start["trial_id"], t["id"]);
    (t["id"].as_i64().unwrap(), ws)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_path_whose_span_is_huge_is_refused_before_any_work() {
    let s = start().await;
    for t_end in [1e12, 1e300, 1e17, 1e6, 1e5] {
        let samples = json!([{"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.1, "omega": 0.0}, {"t": t_end, "x": 1.0, "y": 0.0, "theta": 0.0, "v": 0.1, "omega": 0.0}]);
        let t0 = Instant::now();
        let (code, v) = s.call("POST", "/api/v1/paths", Some(json!({"name": "long", "samples": samples}))).await;
        assert_eq!(code, 422, "t = {t_end}: {v}");
        assert_eq!(v["field"], "samples[1].t", "{v}");
        assert!(t0.elapsed() < Duration::from_secs(5), "refused at once");
    }
    // CSV too, and a valid short upload still works.
    let (code, _, body) = s
        .raw(
            "POST",
            "/api/v1/paths?name=c",
            Some(("text/csv", b"t,x,y,theta,v,omega\n0,0,0,0,0.1,0\n1e12,1,0,0,0.1,0\n".to_vec())),
            Some(&format!("Bearer {ADMIN}")),
        )
        .await;
    assert_eq!(code, 422, "{body}");
    assert!(s.health_ms().await < 5000);
    s.short_path().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_path_too_long_for_one_start_trial_message_is_refused_when_created() {
    let s = start().await;
    let (_, o) = s.call("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": [{"y": 1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}, {"y": -1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}]}))).await;
    let (code, v) = s.call("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 20000.0}}))).await;
    assert_eq!(code, 422, "{v}");
    assert_eq!(v["field"], "spec.target_duration", "{v}");
    assert!(v["message"].as_str().unwrap().contains("frame limit"), "{v}");
    let (code, v) = s.call("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 1538.0}}))).await;
    assert_eq!(code, 201, "the paper's trial fits: {v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_connection_replaces_the_first_and_estop_reaches_the_live_one() {
    let s = start().await;
    let (robot, token) = s.robot("twin").await;
    let mut a = agent(s.port, &token, None).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut b = agent(s.port, &token, None).await;
    // The older session is told why and closed.
    let told = next_text(&mut a, 5).await.expect("the replaced session is told");
    assert!(told["message"].as_str().unwrap_or("").contains("replaced"), "{told}");
    assert!(next_text(&mut a, 5).await.is_none(), "the replaced session is closed");
    let (_, r) = s.call("GET", &format!("/api/v1/robots/{robot}"), None).await;
    assert_eq!(r["link"], "online", "the newer session keeps the robot online");
    let (_, r) = s.call("POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!(r["delivered"], true, "{r}");
    assert!(until(&mut b, "estop", 5).await.is_some(), "the live session receives the e-stop");
    b.close(None).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, r) = s.call("GET", &format!("/api/v1/robots/{robot}"), None).await;
    assert_eq!(r["link"], "offline");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hello_reconciles_trials_the_agent_no_longer_holds() {
    let s = start().await;
    let (robot, token) = s.robot("restarter").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    ws.send(telemetry(trial, 0..10)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 9);
    drop(ws);
    // The agent restarts without the trial.
    let _ws = agent(s.port, &token, Some(vec![])).await;
    let t = wait_status(&s, trial, 5, |t| t["status"] == "interrupted").await;
    assert_eq!(t["status"], "interrupted", "{t}");
    assert!(t["error"].as_str().unwrap().contains("without this trial"), "{t}");
    let (code, v) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 201, "the robot is free again: {v}");
}

/// A robot is online, and takes trials, only once its hello has been
/// reconciled: a trial started between the connection and the hello would
/// otherwise be ended by that hello, which could not list it (the fleet
/// e2e's flake: `interrupted` 5 ms after it was created).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trial_started_as_an_agent_connects_is_not_ended_by_its_hello() {
    let s = start().await;
    let (robot, token) = s.robot("connecting").await;
    let path = s.short_path().await;
    let mut ws = connect(s.port, &token).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, r) = s.call("GET", &format!("/api/v1/robots/{robot}"), None).await;
    assert_eq!(r["link"], "offline", "no hello yet: {r}");
    let (code, v) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 409, "{v}");
    assert!(v["message"].as_str().unwrap().contains("offline"), "{v}");
    send_hello(&mut ws, Some(vec![])).await;
    s.wait_online(robot, "after its hello").await;
    let (code, t) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 201, "{t}");
    assert_eq!(until(&mut ws, "start_trial", 5).await.expect("start_trial reaches the agent")["trial_id"], t["id"]);
    let trial = t["id"].as_i64().unwrap();
    ws.send(telemetry(trial, 0..10)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 9);
    assert_eq!(wait_status(&s, trial, 1, |_| true).await["status"], "running");
    // A peer that says no hello is online from its first other message.
    let (other, token) = s.robot("no-hello").await;
    let mut quiet = connect(s.port, &token).await;
    quiet.send(Message::Text(json!({"type": "status", "live": live(0.0)}).to_string().into())).await.unwrap();
    s.wait_online(other, "after its first message").await;
}

/// An ack is cumulative, so batches stored together get one: 20 batches
/// sent while another transaction holds the write lock are stored when it
/// commits, and answered with at most 3 acks (one each before), each
/// higher than the one before and the last for seq 19; all 20 are stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_stored_together_get_one_ack() {
    let s = start().await;
    let (robot, token) = s.robot("batcher").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    let pool = aros_server::store::db::connect(&common::database(&s.dir.join("aros.db"))).await.unwrap();
    let lock = aros_server::store::db::begin_write(&pool).await.unwrap();
    for seq in 0..20 {
        ws.send(telemetry(trial, [seq])).await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    lock.rollback().await.unwrap();
    // Every ack, until the link has been quiet for a second.
    let mut acks = Vec::new();
    while let Some(m) = next_text(&mut ws, if acks.last() == Some(&19) { 1 } else { 10 }).await {
        if m["type"] == "ack" {
            acks.push(m["upto"].as_u64().unwrap());
        }
    }
    assert_eq!(acks.last(), Some(&19), "{acks:?}");
    assert!(acks.windows(2).all(|w| w[0] < w[1]), "acks go up: {acks:?}");
    assert!(acks.len() <= 3, "20 batches stored together got {} acks: {acks:?}", acks.len());
    let t = wait_status(&s, trial, 5, |t| t["telemetry_samples"] == 20).await;
    assert_eq!(t["telemetry_samples"], 20, "{t}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_link_refuses_bad_seqs_late_samples_early_ends_and_flips() {
    let s = start().await;
    let (robot, token) = s.robot("forger").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    // seq 2^63 does not fit: refused, naming seq, nothing stored or acked.
    ws.send(telemetry(trial, [1u64 << 63])).await.unwrap();
    let e = until(&mut ws, "error", 5).await.unwrap();
    assert!(e["message"].as_str().unwrap().contains("`seq`"), "{e}");
    ws.send(telemetry(trial, 0..5)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 4);
    // An end claiming 0 samples (or 3) while 5 are stored is refused.
    for total in [0, 3, 9] {
        ws.send(end_report(trial, "completed", total)).await.unwrap();
        let e = until(&mut ws, "error", 5).await.unwrap();
        assert!(e["message"].as_str().unwrap().contains("resend"), "{e}");
    }
    assert_eq!(wait_status(&s, trial, 1, |_| true).await["status"], "running");
    ws.send(end_report(trial, "completed", 5)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 4);
    assert_eq!(wait_status(&s, trial, 5, |t| t["status"] == "completed").await["status"], "completed");
    // Sealed: new samples are refused, a resend of stored ones is acked, flips are ignored.
    ws.send(telemetry(trial, 5..8)).await.unwrap();
    let e = until(&mut ws, "error", 5).await.unwrap();
    assert!(e["message"].as_str().unwrap().contains("sealed"), "{e}");
    ws.send(telemetry(trial, 0..5)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 4);
    ws.send(end_report(trial, "failed", 5)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t = wait_status(&s, trial, 1, |_| true).await;
    assert_eq!((t["status"].as_str(), t["telemetry_samples"].as_i64()), (Some("completed"), Some(5)), "{t}");
    // The link is still up after all these errors.
    ws.send(telemetry(trial, 0..1)).await.unwrap();
    assert!(until(&mut ws, "ack", 5).await.is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn error_replies_do_not_echo_the_input_and_a_non_reader_is_slowed_not_buffered() {
    let s = start().await;
    let (_, token) = s.robot("flooder").await;
    let mut ws = agent(s.port, &token, None).await;
    let junk = format!("{{\"type\": \"{}\"}}", "x".repeat(512 << 10));
    ws.send(Message::Text(junk.clone().into())).await.unwrap();
    let e = until(&mut ws, "error", 5).await.unwrap();
    assert!(e["message"].as_str().unwrap().len() < 1024, "the error quotes at most a clip of the input");
    // Send 300 half-megabyte frames without reading a reply; the server stays responsive.
    let (mut tx, _rx) = ws.split();
    let flood = tokio::spawn(async move {
        for _ in 0..300 {
            if tokio::time::timeout(Duration::from_secs(2), tx.send(Message::Text(junk.clone().into()))).await.map(|r| r.is_err()).unwrap_or(true) {
                break; // backpressure (or the server closed the link)
            }
        }
    });
    for _ in 0..5 {
        assert!(s.health_ms().await < 5000);
    }
    let _ = tokio::time::timeout(Duration::from_secs(60), flood).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_requests_time_out_and_surplus_connections_get_503() {
    let s = start_with(Limits { max_connections: 40, header_read_timeout: Duration::from_secs(1), ..Default::default() }).await;
    let mut stalled = Vec::new();
    for _ in 0..40 {
        let mut c = tokio::net::TcpStream::connect(("127.0.0.1", s.port)).await.unwrap();
        c.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n").await.unwrap();
        stalled.push(c);
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    // Every slot holds a stalled request head: a whole request still gets
    // through, because the oldest stalled connection makes room.
    assert!(s.health_ms().await < 2000, "a health check is served during the stall flood");
    let mut b = [0u8; 64];
    let n = tokio::time::timeout(Duration::from_secs(2), stalled[0].read(&mut b)).await.expect("the oldest stalled one was closed");
    assert_eq!(n.unwrap_or(0), 0);
    // The others are closed by the header read timeout.
    for c in stalled.iter_mut().skip(1) {
        let mut b = [0u8; 256];
        let n = tokio::time::timeout(Duration::from_secs(5), c.read(&mut b)).await.expect("closed within the timeout");
        assert!(n.map(|n| n == 0 || String::from_utf8_lossy(&b[..n]).contains("408")).unwrap_or(true));
    }
    drop(stalled);
    tokio::time::sleep(Duration::from_millis(200)).await;
    // Every slot busy with a request (a body that never comes): one more
    // connection is answered 503 with Retry-After at once, and closed.
    let mut busy = Vec::new();
    for _ in 0..40 {
        let mut c = tokio::net::TcpStream::connect(("127.0.0.1", s.port)).await.unwrap();
        let head = format!(
            "POST /api/v1/robots HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{"
        );
        c.write_all(head.as_bytes()).await.unwrap();
        busy.push(c);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut extra = tokio::net::TcpStream::connect(("127.0.0.1", s.port)).await.unwrap();
    let mut buf = Vec::new();
    tokio::time::timeout(Duration::from_secs(3), extra.read_to_end(&mut buf)).await.expect("answered at once").unwrap();
    let text = String::from_utf8_lossy(&buf);
    assert!(text.starts_with("HTTP/1.1 503") && text.to_ascii_lowercase().contains("retry-after"), "{text}");
    drop(busy);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(s.health_ms().await < 5000, "served again once the busy connections are gone");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulations_are_cancellable_and_the_queue_is_bounded() {
    let s = start().await;
    let path = s.short_path().await;
    let heavy = json!({"controller": "nmpc", "params": {"horizon": 200}});
    // Batches of 12 fill the queue of MAX_WAITING; the one that does not fit is refused.
    let mut ids: Vec<i64> = Vec::new();
    for _ in 0..aros_server::trials::queue::MAX_WAITING / 12 {
        let (code, v) = s.call("POST", "/api/v1/simulations", Some(json!({"path_id": path, "controllers": vec![heavy.clone(); 12]}))).await;
        assert_eq!(code, 202, "{v}");
        ids.extend(v["trial_ids"].as_array().unwrap().iter().map(|i| i.as_i64().unwrap()));
    }
    let (code, h, body) = s
        .raw(
            "POST",
            "/api/v1/simulations",
            Some(("application/json", json!({"path_id": path, "controllers": vec![heavy; 12]}).to_string().into_bytes())),
            Some(&format!("Bearer {ADMIN}")),
        )
        .await;
    assert_eq!(code, 503, "{body}");
    assert!(h.get("retry-after").is_some(), "503 says when to retry");
    assert!(body.contains("queue is full"), "{body}");
    for id in &ids {
        let (code, _) = s.call("POST", &format!("/api/v1/trials/{id}/stop"), None).await;
        assert_eq!(code, 200);
    }
    // Stopped runs give up their slots: a short PD simulation finishes soon.
    let (code, v) = s.call("POST", "/api/v1/simulations", Some(json!({"path_id": path, "controllers": ["pd"]}))).await;
    assert_eq!(code, 202, "{v}");
    let pd = v["trial_ids"][0].as_i64().unwrap();
    let t = wait_status(&s, pd, 60, |t| t["status"] == "completed").await;
    assert_eq!(t["status"], "completed", "{t}");
    for id in &ids {
        let (_, t) = s.call("GET", &format!("/api/v1/trials/{id}"), None).await;
        assert_eq!(t["status"], "stopped", "{t}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_safety_stopped_simulation_is_failed_with_its_reason() {
    // The issue's trigger, an NMPC with dt = 1e-320, is now refused at the door.
    let s = start().await;
    let path = s.short_path().await;
    let (code, v) =
        s.call("POST", "/api/v1/simulations", Some(json!({"path_id": path, "controllers": [{"controller": "nmpc", "params": {"dt": 1e-320}}]}))).await;
    assert_eq!((code, v["field"].as_str()), (422, Some("controllers[0].params.dt")), "{v}");
    // A run that a safety stop really ends early (a fence that excludes the
    // start: the geofence stops it at the first motor tick) is stored as
    // failed, with the reason, and keeps its telemetry and metrics.
    let dir = std::env::temp_dir().join(format!("aros-hard-stop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (_, _, st) = build_app(&config(&dir, ADMIN)).await.unwrap();
    let p = aros_agent::orchard::Path::orchard(
        &aros_agent::orchard::Orchard::simcoe(),
        &aros_agent::orchard::PathSpec { target_duration: 30.0, ..Default::default() },
    );
    let mut cfg = aros_agent::trial::TrialConfig::default();
    cfg.safety.geofence_margin_m = -100.0;
    let r = aros_agent::trial::run_trial_on(&cfg, &p, &mut |_| {}).unwrap();
    assert_eq!(r.stop, Some(aros_agent::trial::SafetyStop::Geofence));
    let text = serde_json::to_string(&p).unwrap();
    let pid = sqlx::query_scalar::<_, i64>(
        "INSERT INTO paths (name, source, samples, duration_s, length_m, created_at) VALUES ('p', 'generated', $1, 30, 1, 0) RETURNING id",
    )
    .bind(text)
    .fetch_one(&st.pool)
    .await
    .unwrap();
    let id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO trials (kind, path_id, controller, params, config, status, created_at) VALUES ('simulation', $1, 'pd', '{}', '{}', 'running', 0) RETURNING id",
    )
    .bind(pid)
    .fetch_one(&st.pool)
    .await
    .unwrap();
    aros_server::simulation::store(&st, id, &r).await.unwrap();
    let (status, error): (String, Option<String>) =
        sqlx::query_as("SELECT status, error FROM trials WHERE id = $1").bind(id).fetch_one(&st.pool).await.unwrap();
    let n = aros_server::store::telemetry::count(&st.pool, id).await.unwrap();
    assert_eq!(status, "failed");
    assert!(error.as_deref().unwrap_or("").contains("safety stop") && error.as_deref().unwrap_or("").contains("geofence"), "{error:?}");
    assert_eq!(n as usize, r.records.len(), "its telemetry is kept");
    let back = aros_server::store::telemetry::records(&st.pool, id).await.unwrap();
    assert!(back == r.records, "the stored telemetry is the simulated one, bit for bit");
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_is_strict_revocable_and_rotates_with_the_admin_variable() {
    let s = start().await;
    let op = |scheme: &str| format!("{scheme} {ADMIN}");
    let (code, _, _) = s.raw("GET", "/api/v1/robots", None, Some(&op("bearer"))).await;
    assert_eq!(code, 200, "the scheme is case-insensitive");
    let (code, h, _) = s.raw("GET", &format!("/api/v1/robots?token={ADMIN}"), None, None).await;
    assert_eq!(code, 401, "a token in the URL is never a credential");
    assert_eq!(h.get("www-authenticate").and_then(|v| v.to_str().ok()), Some("Bearer"));
    for name in ["content-security-policy", "x-content-type-options", "x-frame-options", "referrer-policy"] {
        assert!(h.get(name).is_some(), "{name} is set");
    }
    let (code, _, page) = s.raw("GET", "/%3Cscript%3Ealert(1)%3C/script%3E<b>", None, None).await;
    assert!(code == 404 || code == 503, "{code}");
    assert!(!page.contains("<script>") && !page.contains("<b>"), "the 404 page escapes the path: {page}");
    // Issue, use, revoke an operator token.
    let (code, t) = s.call("POST", "/api/v1/tokens", Some(json!({"label": "tablet"}))).await;
    assert_eq!(code, 201, "{t}");
    let tablet = t["token"].as_str().unwrap().to_string();
    let (code, _, _) = s.raw("GET", "/api/v1/robots", None, Some(&format!("Bearer {tablet}"))).await;
    assert_eq!(code, 200);
    let mut req = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(format!("ws://127.0.0.1:{}/api/v1/live", s.port)).unwrap();
    req.headers_mut().insert("authorization", format!("Bearer {tablet}").parse().unwrap());
    let (mut live, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let (code, _, _) = s.raw("DELETE", &format!("/api/v1/tokens/{}", t["id"]), None, Some(&op("Bearer"))).await;
    assert_eq!(code, 204);
    let (code, _, _) = s.raw("GET", "/api/v1/robots", None, Some(&format!("Bearer {tablet}"))).await;
    assert_eq!(code, 401, "a revoked token is refused");
    let ended = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = live.next().await {
            if let Message::Close(f) = m {
                return f.map(|f| f.reason.to_string());
            }
        }
        None
    })
    .await
    .expect("the revoked token's live stream ends within the check interval");
    assert!(ended.unwrap_or_default().contains("revoked"));
    // Revoking a robot's token closes its link.
    let (_, token) = s.robot("revoked").await;
    let mut ws = agent(s.port, &token, None).await;
    let (_, list) = s.call("GET", "/api/v1/tokens", None).await;
    assert!(list.as_array().unwrap().iter().all(|t| t.get("hash").is_none() && t.get("token").is_none()), "no secrets listed");
    let rid = list.as_array().unwrap().iter().find(|t| t["label"] == "revoked").unwrap()["id"].clone();
    let (code, _) = s.call("DELETE", &format!("/api/v1/tokens/{rid}"), None).await;
    assert_eq!(code, 204);
    let told = until(&mut ws, "error", 5).await.expect("the agent is told");
    assert!(told["message"].as_str().unwrap().contains("revoked"), "{told}");
    // Restarting with a new AROS_ADMIN_TOKEN retires the old one.
    let (_, _, _) = build_app(&config(&s.dir, "aros_op_rotated")).await.unwrap();
    let (code, _, _) = s.raw("GET", "/api/v1/robots", None, Some(&op("Bearer"))).await;
    assert_eq!(code, 401, "the old admin token stops working");
    let (code, _, _) = s.raw("GET", "/api/v1/robots", None, Some("Bearer aros_op_rotated")).await;
    assert_eq!(code, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_api_error_is_json_and_bodies_are_typed_strictly() {
    let s = start().await;
    let auth = format!("Bearer {ADMIN}");
    let big = vec![b' '; 17 << 20];
    type Case<'a> = (&'a str, &'a str, Option<(&'a str, Vec<u8>)>, u16);
    let cases: Vec<Case> = vec![
        ("GET", "/api/v1/trials/abc", None, 400),
        ("GET", "/api/v1/trials?limit=many", None, 400),
        ("GET", "/api/v1/live", None, 400),
        ("POST", "/api/v1/paths", Some(("application/json", big)), 413),
        ("POST", "/api/v1/robots", Some(("application/jsonXYZ", br#"{"name": "x"}"#.to_vec())), 400),
        ("POST", "/api/v1/paths", Some(("application/jsonXYZ", br#"{"orchard_id": 1}"#.to_vec())), 400),
        ("POST", "/api/v1/robots", Some(("application/json", br#"["x"]"#.to_vec())), 400),
        ("POST", "/api/v1/trials", Some(("application/json", br#"[1, 1, "pd"]"#.to_vec())), 400),
        ("DELETE", "/api/v1/health", None, 405),
    ];
    for (method, path, body, want) in cases {
        let (code, h, text) = s.raw(method, path, body, Some(&auth)).await;
        assert!(code == want || (want == 400 && code == 426), "{method} {path}: {code} {text:.200}");
        assert!(h.get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("").starts_with("application/json"), "{method} {path}: {text:.200}");
        let v: Value = serde_json::from_str(&text).unwrap_or_else(|_| panic!("{method} {path}: not JSON: {text:.200}"));
        assert!(v["error"].is_string() && v["message"].is_string(), "{v}");
    }
    let (code, v) = s.call("POST", "/api/v1/robots", Some(json!({"name": "ok-1"}))).await;
    assert_eq!(code, 201, "a plain object is still fine: {v}");
}

/// A real robot's records carry no ground truth. Its trial completes with
/// the paper's metrics against the estimate, and every truth-based figure
/// is absent (null or empty), never zero.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_trial_without_ground_truth_has_no_truth_metrics() {
    let s = start().await;
    let (robot, token) = s.robot("field-robot").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    let samples: Vec<Value> = (0..50u64)
        .map(|i| {
            let mut r = record(i as f64 * 0.04);
            for k in ["truth", "truth_twist", "slip"] {
                r.as_object_mut().unwrap().remove(k);
            }
            r["estimate"]["x"] = json!(i as f64 * 0.02 + 0.01);
            r["reference"]["x"] = json!(i as f64 * 0.02);
            json!({"seq": i, "record": r})
        })
        .collect();
    ws.send(Message::Text(json!({"type": "telemetry", "trial_id": trial, "samples": samples}).to_string().into())).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 49);
    ws.send(end_report(trial, "completed", 50)).await.unwrap();
    let t = wait_status(&s, trial, 5, |t| t["status"] == "completed").await;
    let m = &t["metrics"];
    assert!((m["rmse"]["x"].as_f64().unwrap() - 0.01).abs() < 1e-9, "against the estimate: {m}");
    for k in ["rmse_truth", "tturn_truth", "localization", "cross_track_truth", "max_errors"] {
        assert!(m[k].is_null(), "{k} is absent, not zero: {m}");
    }
    let (_, _, csv) = s.raw("GET", &format!("/api/v1/trials/{trial}/telemetry?format=csv"), None, Some(&format!("Bearer {ADMIN}"))).await;
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(&row[2..5], &["", "", ""], "truth columns are empty: {csv:.300}");
    let (_, series) = s.call("GET", &format!("/api/v1/trials/{trial}/series"), None).await;
    assert!(series["x"].as_array().unwrap().iter().all(|v| v.is_null()) && series["x_est"][0].is_number(), "{series:.300}");
    let (code, c) = s.call("POST", "/api/v1/comparisons", Some(json!({"trial_ids": [trial]}))).await;
    assert_eq!(code, 200, "{c}");
    assert!(c["trials"][0]["rmse_truth"].is_null() && c["trials"][0]["improvement_pct"]["rmse_truth"].is_null(), "{c}");
}

/// `ended` goes only to agents whose hello lists the feature: a plain
/// protocol v1 peer sees only the message types it knows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ended_is_sent_only_to_agents_that_ask_for_it() {
    let s = start().await;
    let path = s.short_path().await;
    for featured in [false, true] {
        let (robot, token) = s.robot(if featured { "featured" } else { "plain" }).await;
        let mut req = format!("ws://127.0.0.1:{}/api/v1/agent", s.port).into_client_request().unwrap();
        req.headers_mut().insert("Authorization", format!("Bearer {token}").parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
        let features = if featured { json!(["ended"]) } else { json!([]) };
        let hello = json!({"type": "hello", "protocol": 1, "robot": "x", "capabilities": {"controllers": [], "motors": "sim", "time_scale": 1.0, "features": features}});
        ws.send(Message::Text(hello.to_string().into())).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        let (code, t) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd", "force": true}))).await;
        assert_eq!(code, 201, "{t}");
        let trial = t["id"].as_i64().unwrap();
        ws.send(telemetry(trial, 0..3)).await.unwrap();
        ws.send(end_report(trial, "completed", 3)).await.unwrap();
        let mut kinds = Vec::new();
        while let Some(v) = next_text(&mut ws, 1).await {
            kinds.push(v["type"].as_str().unwrap_or("").to_string());
        }
        assert_eq!(kinds.iter().any(|k| k == "ended"), featured, "{kinds:?}");
        assert!(kinds.iter().all(|k| ["start_trial", "ack", "ended"].contains(&k.as_str())), "{kinds:?}");
    }
}

/// Retention: a finished trial is deleted with its telemetry and the file
/// shrinks; an active one is refused until stopped; a bulk delete needs its
/// `before`; errors name what is wrong.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deleting_finished_trials_removes_their_telemetry_and_shrinks_the_file() {
    let s = start().await;
    let path = s.short_path().await;
    let (code, v) = s.call("POST", "/api/v1/simulations", Some(json!({"path_id": path, "controllers": ["pd", "clf", "smc", "pd", "clf", "smc"]}))).await;
    assert_eq!(code, 202, "{v}");
    let ids: Vec<i64> = v["trial_ids"].as_array().unwrap().iter().map(|i| i.as_i64().unwrap()).collect();
    for id in &ids {
        let t = wait_status(&s, *id, 120, |t| t["status"] == "completed").await;
        assert_eq!(t["status"], "completed", "{t}");
    }
    let db = s.dir.join("aros.db");
    let (_, t) = s.call("GET", &format!("/api/v1/trials/{}", ids[0]), None).await;
    let per_trial = t["telemetry_samples"].as_u64().unwrap();
    assert!(per_trial > 200, "{t}");
    // The database on disk: its file and its write-ahead log.
    let on_disk = || ["", "-wal"].iter().map(|x| std::fs::metadata(format!("{}{x}", db.display())).map(|m| m.len()).unwrap_or(0)).sum::<u64>();
    let size_full = on_disk();

    let (code, d) = s.call("DELETE", &format!("/api/v1/trials/{}", ids[0]), None).await;
    assert_eq!(code, 200, "{d}");
    assert_eq!((d["trials"].as_u64(), d["samples"].as_u64()), (Some(1), Some(per_trial)), "{d}");
    let (code, e) = s.call("GET", &format!("/api/v1/trials/{}", ids[0]), None).await;
    assert_eq!(code, 404, "{e}");
    let (code, e) = s.call("GET", &format!("/api/v1/trials/{}/telemetry", ids[0]), None).await;
    assert_eq!(code, 404, "{e}");
    let (code, e) = s.call("DELETE", &format!("/api/v1/trials/{}", ids[0]), None).await;
    assert_eq!(code, 404, "{e}");

    // A running trial is refused, named, until it is stopped.
    let (_, v) =
        s.call("POST", "/api/v1/simulations", Some(json!({"path_id": path, "controllers": [{"controller": "nmpc", "params": {"horizon": 200}}]}))).await;
    let busy = v["trial_ids"][0].as_i64().unwrap();
    wait_status(&s, busy, 30, |t| t["status"] == "running").await;
    let (code, e) = s.call("DELETE", &format!("/api/v1/trials/{busy}"), None).await;
    assert_eq!(code, 409, "{e}");
    assert!(e["message"].as_str().unwrap().contains("stop it"), "{e}");

    // The bulk delete needs `before`; with it, every sealed trial before then goes.
    let (code, e) = s.call("DELETE", "/api/v1/trials", None).await;
    assert_eq!(code, 422, "{e}");
    assert!(e["message"].as_str().unwrap().contains("before"), "{e}");
    let (code, d) = s.call("DELETE", "/api/v1/trials?before=1e12", None).await;
    assert_eq!(code, 200, "{d}");
    assert_eq!(d["trials"].as_u64(), Some(ids.len() as u64 - 1), "the running one stays: {d}");
    assert!(d["freed_bytes"].as_i64().unwrap() > 0, "{d}");
    let (_, left) = s.call("GET", "/api/v1/trials", None).await;
    assert_eq!(left.as_array().unwrap().iter().map(|t| t["id"].as_i64().unwrap()).collect::<Vec<_>>(), vec![busy]);
    // SQLite's file shrinks (incremental vacuum); PostgreSQL keeps its
    // files and reports what VACUUM gave back, checked above.
    if std::env::var(aros_server::store::db::TEST_POSTGRES).is_err() {
        let size_after = on_disk();
        eprintln!("on disk: {size_full} -> {size_after} bytes; {d}");
        assert!(size_after * 2 < size_full, "the file shrinks: {size_full} -> {size_after} bytes");
    }

    let (code, _) = s.call("POST", &format!("/api/v1/trials/{busy}/stop"), None).await;
    assert_eq!(code, 200);
    let (code, d) = s.call("DELETE", &format!("/api/v1/trials/{busy}"), None).await;
    assert_eq!(code, 200, "a stopped simulation is sealed and goes: {d}");
    // No row outlives its trial (PostgreSQL's rows have no foreign key).
    let pool = aros_server::store::db::connect(&config(&s.dir, ADMIN).db).await.unwrap();
    for table in ["telemetry", "telemetry_blocks"] {
        let (orphans,): (i64,) = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table} WHERE trial_id NOT IN (SELECT id FROM trials)")))
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(orphans, 0, "{table} keeps {orphans} rows of deleted trials");
    }
}

/// Another connection that holds the database against the service's writes,
/// as a stuck writer would: SQLite's write lock (`BEGIN IMMEDIATE`; the
/// service's writes fail after their 5 s busy wait), or on PostgreSQL an
/// exclusive lock on `robots` (its writes there wait). Dropped, it lets go.
async fn hold_database(s: &Server) -> sqlx::AnyConnection {
    use sqlx::{Connection, Executor};
    sqlx::any::install_default_drivers();
    let url = if s.db.starts_with("postgres") { s.db.clone() } else { format!("sqlite://{}", s.db) };
    let mut c = sqlx::AnyConnection::connect(&url).await.unwrap();
    if s.db.starts_with("postgres") {
        c.execute("BEGIN; LOCK TABLE robots IN ACCESS EXCLUSIVE MODE").await.unwrap();
    } else {
        c.execute("BEGIN IMMEDIATE").await.unwrap();
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_reaches_the_robot_while_the_database_is_held_and_is_stored_after() {
    let s = start().await;
    let (robot, token) = s.robot("held").await;
    let mut ws = agent(s.port, &token, Some(vec![])).await;
    s.wait_online(robot, "after its hello").await;
    let lock = hold_database(&s).await;
    // The robot's own e-stop: at the agent at once, though nothing can be stored.
    let t0 = Instant::now();
    let press = tokio::spawn({
        let url = s.url(&format!("/api/v1/robots/{robot}/estop"));
        async move { reqwest::Client::new().post(url).bearer_auth(ADMIN).timeout(Duration::from_secs(30)).send().await.unwrap().json::<Value>().await.unwrap() }
    });
    until(&mut ws, "estop", 5).await.expect("the e-stop reaches the agent while the database is held");
    let at_agent = t0.elapsed();
    assert!(at_agent < Duration::from_millis(500), "the e-stop took {at_agent:?} to reach the agent");
    let answer = press.await.unwrap();
    assert_eq!((answer["delivered"].as_bool(), answer["stored"].as_bool()), (Some(true), Some(false)), "{answer}");
    // The fleet's e-stop too.
    let t0 = Instant::now();
    let (code, fleet) = s.call("POST", "/api/v1/estop", None).await;
    assert_eq!(code, 200, "{fleet}");
    assert_eq!(fleet["delivered"], json!([robot]), "{fleet}");
    until(&mut ws, "estop", 5).await.expect("the fleet e-stop reaches the agent");
    assert!(t0.elapsed() < Duration::from_secs(3), "the fleet e-stop answered in {:?}", t0.elapsed());
    // Not ready while the latches wait; a release waits for them and is refused.
    let (code, ready) = s.call("GET", "/api/v1/health/ready", None).await;
    assert_eq!(code, 503, "{ready}");
    assert!(ready["pending_latches"].as_u64().unwrap() >= 1, "{ready}");
    let (code, refused) = s.call("POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 503, "{refused}");
    assert!(refused["message"].as_str().unwrap().contains("not stored yet"), "{refused}");
    // Let go: the latches and their audit entries are stored, in order.
    drop(lock);
    let deadline = Instant::now() + Duration::from_secs(20);
    while s.call("GET", "/api/v1/health/ready", None).await.0 != 200 {
        assert!(Instant::now() < deadline, "the latches are stored once the database is free");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(s.call("GET", &format!("/api/v1/robots/{robot}"), None).await.1["estop"], json!(true));
    let (_, log) = s.call("GET", "/api/v1/audit", None).await;
    let actions: Vec<&str> = log.as_array().unwrap().iter().map(|e| e["action"].as_str().unwrap()).collect();
    assert_eq!(actions.iter().filter(|a| **a == "estop" || **a == "estop_fleet").count(), 2, "{actions:?}");
    // With the latches stored, the release goes through.
    let (code, _) = s.call("POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 200);
    until(&mut ws, "release", 5).await.expect("the release reaches the agent");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_the_database_refused_is_answered_retry_and_stored_when_sent_again() {
    let s = start().await;
    if s.db.starts_with("postgres") {
        // Its writes wait on a lock instead of failing: nothing to retry.
        return;
    }
    let (robot, token) = s.robot("retried").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    ws.send(telemetry(trial, 0..5)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 5).await.unwrap()["upto"], 4);
    let lock = hold_database(&s).await;
    ws.send(telemetry(trial, 5..10)).await.unwrap();
    let retry = until(&mut ws, "retry", 15).await.expect("a refused batch is answered retry");
    assert_eq!(retry["trial_id"], json!(trial), "{retry}");
    assert!(retry["after_ms"].as_u64().unwrap() > 0 && retry["message"].as_str().unwrap().contains("storage"), "{retry}");
    let (_, ready) = s.call("GET", "/api/v1/health/ready", None).await;
    assert!(ready["writer_fault"].is_string(), "the writer's fault is reported: {ready}");
    drop(lock);
    // The same link: the agent sends the batch again and it is stored.
    ws.send(telemetry(trial, 5..10)).await.unwrap();
    assert_eq!(until(&mut ws, "ack", 10).await.unwrap()["upto"], 9);
    let t = wait_status(&s, trial, 5, |t| t["telemetry_samples"] == 10).await;
    assert_eq!(t["telemetry_samples"], 10, "{t}");
}

/// Sends `n` samples of `trial` from `from` in batches of 500, reading
/// replies as it goes; returns the highest `upto` acked and the first
/// `retry` seen.
async fn send_samples(ws: &mut Ws, trial: i64, from: u64, n: u64) -> (Option<u64>, Option<Value>) {
    let (mut acked, mut retry) = (None, None);
    let mut seq = from;
    while seq < from + n {
        let end = (seq + 500).min(from + n);
        ws.send(telemetry(trial, seq..end)).await.unwrap();
        seq = end;
        while let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_millis(1), ws.next()).await {
            let v: Value = serde_json::from_str(&t).unwrap();
            match v["type"].as_str() {
                Some("ack") => acked = acked.max(v["upto"].as_u64()),
                Some("retry") if retry.is_none() => retry = Some(v),
                _ => {}
            }
        }
    }
    // The answers still to come.
    let deadline = Instant::now() + Duration::from_secs(20);
    while acked.is_none_or(|a| a + 1 < from + n) && Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_secs(6), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["type"].as_str() {
                    Some("ack") => acked = acked.max(v["upto"].as_u64()),
                    Some("retry") => {
                        retry.get_or_insert(v);
                        break;
                    }
                    _ => {}
                }
            }
            _ => break,
        }
    }
    (acked, retry)
}

/// SQLite's file and WAL [bytes], and its pages in use [bytes].
fn sqlite_sizes(db: &str) -> (u64, u64) {
    let len = |p: &str| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let on_disk = len(db) + len(&format!("{db}-wal"));
    let c = std::process::Command::new("python3")
        .args(["-c", "import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); print(c.execute('pragma page_count').fetchone()[0]-c.execute('pragma freelist_count').fetchone()[0], c.execute('pragma page_size').fetchone()[0])", db])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&c.stdout);
    let v: Vec<u64> = out.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    (on_disk, v.first().copied().unwrap_or(0) * v.get(1).copied().unwrap_or(0))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_compacted_ingest_gives_its_disk_back() {
    let s = start().await;
    if s.db.starts_with("postgres") {
        return;
    }
    let (robot, token) = s.robot("bulk").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    let n = 150_000;
    let (acked, retry) = send_samples(&mut ws, trial, 0, n).await;
    assert_eq!((acked, retry), (Some(n - 1), None));
    let (peak, _) = sqlite_sizes(&s.db);
    ws.send(end_report(trial, "completed", n)).await.unwrap();
    assert_eq!(wait_status(&s, trial, 10, |t| t["status"] == "completed").await["status"], "completed");
    // Compacted within a few periods; then the file and WAL are given back.
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut disk, mut used) = sqlite_sizes(&s.db);
    while (used > peak / 4 || disk > 3 * used + (16 << 20)) && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(500)).await;
        (disk, used) = sqlite_sizes(&s.db);
    }
    assert!(used <= peak / 4, "compacted: {used} bytes in use, {peak} at the peak");
    assert!(peak > 3 * used + (16 << 20), "the ingest is large enough to tell: {peak} bytes at its peak, {used} in use after");
    let detail = std::process::Command::new("python3")
        .args(["-c", "import sqlite3,sys,os; c=sqlite3.connect(sys.argv[1]); print(os.path.getsize(sys.argv[1]), os.path.getsize(sys.argv[1]+'-wal') if os.path.exists(sys.argv[1]+'-wal') else 0, c.execute('pragma page_count').fetchone(), c.execute('pragma freelist_count').fetchone(), c.execute('pragma auto_vacuum').fetchone())", &s.db])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default();
    assert!(disk <= 3 * used + (16 << 20), "file + WAL {disk} bytes for {used} in use (peak {peak}): file, WAL, pages, free, auto_vacuum {detail}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_is_reported_the_estop_still_works_and_ingest_resumes() {
    let dir = tempfile::Builder::new().prefix("aros-full-").tempdir().unwrap();
    if std::env::var(aros_server::store::db::TEST_POSTGRES).is_ok() {
        return;
    }
    let mounted = std::process::Command::new("mount").args(["-t", "tmpfs", "-o", "size=24m", "tmpfs"]).arg(dir.path()).status().is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: mounting a tmpfs needs root");
        return;
    }
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg("-l").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(dir.path().to_path_buf());
    let db = dir.path().join("aros.db");
    let mut cfg = config(dir.path(), ADMIN);
    cfg.db = db.to_string_lossy().into();
    let (app, _, state) = build_app(&cfg).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(aros_server::http::listener::serve(listener, app, Limits::default(), Some(state.link_runtime.clone()), std::future::pending()));
    let s = Server { port, dir: std::env::temp_dir().join("aros-full-none"), db: cfg.db.clone() };
    let (robot, token) = s.robot("full").await;
    let path = s.short_path().await;
    let (trial, mut ws) = robot_trial(&s, &token, robot, path).await;
    let (acked, _) = send_samples(&mut ws, trial, 0, 1000).await;
    assert_eq!(acked, Some(999));
    // Fill the disk.
    let filler = dir.path().join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let block = vec![0u8; 1 << 16];
        while f.write_all(&block).is_ok() {}
        let _ = f.sync_all();
    }
    let mut from = 1000;
    let mut retry = None;
    // The highest acknowledged seq: everything up to it is stored.
    let mut mark = 999;
    for _ in 0..40 {
        let (a, r) = send_samples(&mut ws, trial, from, 5000).await;
        mark = a.map_or(mark, |a| a.max(mark));
        from += 5000;
        if r.is_some() {
            retry = r;
            break;
        }
    }
    let retry = retry.expect("a batch that does not fit is answered retry");
    assert_eq!(retry["trial_id"], json!(trial));
    let (code, ready) = s.call("GET", "/api/v1/health/ready", None).await;
    assert_eq!(code, 503, "{ready}");
    assert!(ready["writer_fault"].as_str().unwrap_or("").contains("full"), "{ready}");
    // The e-stop does not need the disk.
    let t0 = Instant::now();
    let (code, e) = s.call("POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!((code, e["delivered"].as_bool()), (200, Some(true)), "{e}");
    until(&mut ws, "estop", 5).await.expect("the e-stop reaches the agent on a full disk");
    assert!(t0.elapsed() < Duration::from_secs(3));
    // Space comes back: the batches sent again are stored, with no restart.
    std::fs::remove_file(&filler).unwrap();
    // The answers to the batches sent while it was full come first (more
    // retries among them): read them all before sending again.
    // As an agent does, send again everything past the last ack until all
    // of it is acknowledged. (Not from the stored count: a batch that failed
    // on the full disk can leave a gap before rows a later batch stored,
    // and the ack stays below the gap until it is filled.)
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        while let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_millis(1500), ws.next()).await {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "ack" {
                mark = mark.max(v["upto"].as_u64().unwrap_or(0));
            }
        }
        let (acked, retry) = send_samples(&mut ws, trial, mark + 1, from - (mark + 1)).await;
        mark = acked.map_or(mark, |a| a.max(mark));
        if mark + 1 == from && retry.is_none() {
            break;
        }
        assert!(Instant::now() < deadline, "everything stored once the disk has room: acked {acked:?}, retry {retry:?}");
    }
    let (_, t) = s.call("GET", &format!("/api/v1/trials/{trial}"), None).await;
    assert_eq!(t["telemetry_samples"].as_u64(), Some(from), "every sample once");
    let deadline = Instant::now() + Duration::from_secs(20);
    while s.call("GET", "/api/v1/health/ready", None).await.0 != 200 {
        assert!(Instant::now() < deadline, "ready again once the disk has room");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_status_flood_is_thinned_and_a_huge_hello_is_clipped_so_no_estop_event_is_lost() {
    let s = start().await;
    let (robot, token) = s.robot("chatty").await;
    let mut req = format!("ws://127.0.0.1:{}/api/v1/live", s.port).into_client_request().unwrap();
    req.headers_mut().insert("Authorization", format!("Bearer {ADMIN}").parse().unwrap());
    let (mut live_ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let mut ws = connect(s.port, &token).await;
    // 3 MB of capabilities.
    let names: Vec<String> = (0..3000).map(|i| format!("{i:04}{}", "c".repeat(996))).collect();
    let hello = json!({"type": "hello", "protocol": 1, "robot": "chatty", "trials": [], "capabilities": {"controllers": names, "motors": "m".repeat(100_000), "time_scale": 1.0}});
    ws.send(Message::Text(hello.to_string().into())).await.unwrap();
    let ev = loop {
        match tokio::time::timeout(Duration::from_secs(5), live_ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) if t.contains("\"hello\"") => break t,
            Ok(Some(Ok(_))) => continue,
            other => panic!("no hello event: {other:?}"),
        }
    };
    assert!(ev.len() < 64 << 10, "the hello's live event is {} bytes", ev.len());
    // 3000 statuses as fast as the link takes them, then an e-stop.
    let t0 = Instant::now();
    for i in 0..3000 {
        let m = json!({"type": "status", "live": live(i as f64 / 3000.0), "trial": null});
        ws.send(Message::Text(m.to_string().into())).await.unwrap();
    }
    let flood = t0.elapsed();
    let (code, _) = s.call("POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!(code, 200);
    let (mut statuses, mut lagged) = (0, 0);
    let got = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = live_ws.next().await {
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["type"].as_str() {
                    Some("status") => statuses += 1,
                    Some("lagged") => lagged += 1,
                    Some("estop") if v["robot_id"] == json!(robot) => return true,
                    _ => {}
                }
            }
        }
        false
    })
    .await
    .unwrap_or(false);
    assert!(got, "the e-stop's live event arrives after the flood ({statuses} statuses, {lagged} lagged)");
    let most = (flood.as_millis() / 100) as usize + 3;
    assert!(statuses <= most, "{statuses} of 3000 statuses sent in {flood:?} became live events (at most {most})");
    assert_eq!(lagged, 0, "the dashboard did not fall behind");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_agent_resends_what_the_database_refused_without_reconnecting() {
    let s = start().await;
    if s.db.starts_with("postgres") {
        // Its writes wait on the lock instead of failing: nothing to retry.
        return;
    }
    let (robot, token) = s.robot("field").await;
    let path = s.short_path().await;
    let log = s.dir.join("agent.log");
    let _agent = common::Proc(
        std::process::Command::new(common::agent_binary())
            .args(["run", "--server", &format!("http://127.0.0.1:{}", s.port), "--name", "field", "--time-scale", "1"])
            .arg("--spool")
            .arg(s.dir.join("spool"))
            .env("AROS_ROBOT_TOKEN", &token)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap(),
    );
    s.wait_online(robot, "once the agent runs").await;
    // Parked at the path's start; its RTK fix has to hold 5 s first.
    s.wait_ready(robot, path).await;
    let (code, t) = s.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd"}))).await;
    assert_eq!(code, 201, "{t}");
    let trial = t["id"].as_i64().unwrap();
    // The database is held for 7 s in the middle of the 10 s trial.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let lock = hold_database(&s).await;
    tokio::time::sleep(Duration::from_secs(7)).await;
    drop(lock);
    let t = wait_status(&s, trial, 40, |t| t["status"] == "completed").await;
    let said = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(t["status"], "completed", "{t}\nagent: {said}");
    assert!(t["telemetry_samples"].as_u64().unwrap() >= 250, "{t}");
    assert!(said.contains("sending it again"), "the agent was told to resend: {said}");
    assert!(!said.contains("retrying in"), "the agent did not reconnect: {said}");
}

/// A status whose health crosses thresholds carries the warnings the
/// server found (not what the agent claims), audited once when they start
/// and once when they all clear.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_thresholds_warn_in_the_robot_view_and_the_audit_log() {
    let s = start().await;
    let (robot, token) = s.robot("tired").await;
    let mut ws = agent(s.port, &token, Some(vec![])).await;
    s.wait_online(robot, "after hello").await;
    let status = |health: Value| {
        let mut live = live(0.0);
        live["health"] = health;
        Message::Text(json!({"type": "status", "live": live, "trial": null}).to_string().into())
    };
    let low = json!({"battery": {"percentage": 0.12, "voltage": 43.5, "current": -4.0, "charging": false}, "disk_free_bytes": 50_000_000u64, "spool_samples": 3, "spool_bytes": 900, "warnings": ["link_slow"]});
    ws.send(status(low)).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let warned = loop {
        let (_, r) = s.call("GET", &format!("/api/v1/robots/{robot}"), None).await;
        if r["status"]["health"]["warnings"].as_array().is_some_and(|w| !w.is_empty()) {
            break r;
        }
        assert!(Instant::now() < deadline, "no warnings: {r}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(warned["status"]["health"]["warnings"], json!(["battery_low", "disk_low"]), "the server's thresholds, not the agent's claim");
    // The same reading again is not audited again; a good one clears.
    tokio::time::sleep(Duration::from_millis(150)).await;
    ws.send(status(json!({"battery": {"percentage": 0.12, "voltage": 43.5, "current": -4.0, "charging": false}, "disk_free_bytes": 50_000_000u64})))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(150)).await;
    ws.send(status(json!({"battery": {"percentage": 0.9, "voltage": 52.0, "current": -4.0, "charging": false}, "disk_free_bytes": 50_000_000_000u64})))
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let (_, log) = s.call("GET", "/api/v1/audit", None).await;
        let entries: Vec<&Value> = log.as_array().map(|a| a.iter().filter(|e| e["robot_id"] == robot).collect()).unwrap_or_default();
        let warnings = entries.iter().filter(|e| e["action"] == "health_warning").count();
        let clears = entries.iter().filter(|e| e["action"] == "health_clear").count();
        if clears == 1 {
            assert_eq!(warnings, 1, "{entries:?}");
            let w = entries.iter().find(|e| e["action"] == "health_warning").unwrap();
            assert!(w["detail"].as_str().unwrap().contains("battery low"), "{w}");
            break;
        }
        assert!(Instant::now() < deadline, "no clear in the audit log: {entries:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
