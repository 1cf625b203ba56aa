//! The ingest benchmark: a release `aros-server` process on 127.0.0.1 and
//! N fake agents speaking link protocol v1 over real WebSockets, each
//! holding one robot trial and sending its 25 Hz samples, either as fast as
//! the acks let it (flood: batches of 100, at most 4 unacknowledged) or in
//! real time (one sample every 40 ms and a live status every 250 ms, as
//! `aros-agent` sends them, each agent at its own phase of the period, as
//! a fleet's robots are not in step; `--in-step`: all agents' samples at
//! once). The agents' sockets send each message at once, as `aros-agent`'s
//! do (`NO_DELAY`); `--nagle`: with Nagle's algorithm on. `--timeline`: each 100 ms of the load's ack
//! p50/p99 too, on stderr, to see when the slow acks were sent.
//!
//! Each row prints samples stored per second, the ack latency (a batch's
//! send to the ack that covers it) p50/p99, `/api/v1/health` p99 polled
//! every 20 ms during the load, the e-stop's latency (from the REST
//! request, `POST /api/v1/robots/{id}/estop`, to the `estop` frame at a
//! probe robot's agent, pressed every 50 ms during the load)
//! p50/p99/max, bytes per stored sample on disk, and the
//! samples lost and duplicated: after the load every agent waits (at most
//! 60 s) for the acks of what it sent and reports its trial's end, and each
//! trial's stored count (polled for at most 30 s more) must equal what it
//! sent.
//!
//! ```sh
//! cargo bench -p aros-server --bench ingest                  # the rows of docs/ingest.md
//! cargo bench -p aros-server --bench ingest -- --quick       # short rows
//! cargo bench -p aros-server --bench ingest -- flood:10 rt:200 --seconds 5
//! cargo bench -p aros-server --bench ingest -- flood:200 --sign-in-flood --big-batches   # the e-stop under every flood
//! AROS_INGEST_SERVER=old/aros-server cargo bench -p aros-server --bench ingest   # another build
//! eval "$(bash scripts/postgres.sh start /tmp/pg)"; cargo bench -p aros-server --bench ingest   # SQLite and PostgreSQL
//! ```
//! `--sign-in-flood`: 32 clients sign in with wrong passwords as fast as
//! they are answered, throughout the load; `--big-batches`: one more robot
//! sends 4 MiB telemetry batches (8000 samples), two unacknowledged at
//! most. Neither counts in the samples, acks or losses. `--load-nice N`:
//! the load (agents, sign-ins, big batches) runs N nice steps below the
//! server, PostgreSQL and the probes, as machines elsewhere would.
//! With `AROS_TEST_POSTGRES` set, every row runs on SQLite and then on a
//! new database of that PostgreSQL server (`--backend sqlite` or
//! `--backend postgres`: on that one only); there, bytes per sample are the
//! telemetry tables' and indexes' size (`pg_total_relation_size`).
//! Traffic goes only to loopback; every wait is bounded.

mod common;

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "aros_op_ingest_bench";
/// Samples per flood batch, and batches a flooding agent may have unacknowledged.
const FLOOD_BATCH: u64 = 100;
const FLOOD_WINDOW: usize = 4;
/// The real-time agents' sample period [s].
const PERIOD: Duration = Duration::from_millis(40);
/// The real-time agents' live-status period, as `aros-agent`'s (4 Hz).
const STATUS_PERIOD: Duration = Duration::from_millis(250);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Flood,
    RealTime,
}

struct Server {
    child: Child,
    port: u16,
    dir: std::path::PathBuf,
    /// What `--db` was: the SQLite file's path or the PostgreSQL URL.
    db: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Backend {
    Sqlite,
    Postgres,
}

impl Drop for Server {
    /// Stops the server and removes its directory; when the row failed,
    /// prints the end of the server's stderr first (`server.log` there).
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let log = std::fs::read_to_string(self.dir.join("server.log")).unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(20).collect();
            eprintln!("aros-server's stderr, last {} lines:", tail.len());
            for line in tail.iter().rev() {
                eprintln!("  {line}");
            }
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The server under test: this build's, or `AROS_INGEST_SERVER` (e.g. an
/// older build, for a before/after comparison in one run).
fn server_binary() -> std::path::PathBuf {
    std::env::var_os("AROS_INGEST_SERVER").map(Into::into).unwrap_or_else(|| env!("CARGO_BIN_EXE_aros-server").into())
}

async fn start_server(tag: &str, backend: Backend) -> Server {
    let dir = std::env::temp_dir().join(format!("aros-ingest-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("aros-{}.db", std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()));
    let db = match backend {
        Backend::Sqlite => file.to_string_lossy().into_owned(),
        Backend::Postgres => aros_server::store::db::scratch_database(&file).await.expect("a database on AROS_TEST_POSTGRES"),
    };
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut child = Command::new(server_binary())
        .args(["--db", &db, "--listen", &format!("127.0.0.1:{port}"), "--max-connections", "4096"])
        .args(["--web-dir", dir.to_str().unwrap()])
        .env("AROS_ADMIN_TOKEN", TOKEN)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("server.log")).expect("the server's log"))
        .spawn()
        .expect("aros-server starts");
    common::wait_listening(&mut child);
    Server { child, port, dir, db }
}

async fn call(c: &reqwest::Client, port: u16, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let mut r = c.request(method.parse().unwrap(), format!("http://127.0.0.1:{port}{path}")).bearer_auth(TOKEN).timeout(Duration::from_secs(60));
    if let Some(b) = body {
        r = r.json(&b);
    }
    let resp = r.send().await.expect("the server answers");
    let code = resp.status().as_u16();
    (code, resp.json().await.unwrap_or(Value::Null))
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// tungstenite zero-fills its whole read buffer (128 KiB by default) before
/// every read, a wake-up that finds nothing included: a 25 Hz agent's
/// timer wake-ups cost 3 GB/s of memset at 1000 agents, on the cores the
/// server under test needs. A robot's agent reads a few small frames a
/// second; 4 KiB holds any of them.
fn ws_config() -> tokio_tungstenite::tungstenite::protocol::WebSocketConfig {
    tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default().read_buffer_size(4096)
}

async fn connect(port: u16, token: &str, name: &str, no_delay: bool) -> Ws {
    let mut req = format!("ws://127.0.0.1:{port}/api/v1/agent").into_client_request().unwrap();
    req.headers_mut().insert("Authorization", format!("Bearer {token}").parse().unwrap());
    let (mut ws, _) = tokio::time::timeout(Duration::from_secs(30), tokio_tungstenite::connect_async_with_config(req, Some(ws_config()), no_delay))
        .await
        .expect("connects in 30 s")
        .expect("connects");
    let hello = json!({"type": "hello", "protocol": 1, "robot": name, "trials": [],
        "capabilities": {"controllers": ["pd"], "motors": "sim", "time_scale": 1.0, "features": ["ended"]}});
    ws.send(Message::Text(hello.to_string().into())).await.unwrap();
    ws
}

/// A plausible record: a robot on a line at 0.5 m/s, small errors. Written
/// straight into `out`, as a robot's agent would serialise its typed
/// record: the benchmark's agents share the server's 2 cores, so what they
/// spend building messages is taken from the server under test.
fn record(out: &mut String, seq: u64) {
    use std::fmt::Write;
    let t = seq as f64 * 0.04;
    let _ = write!(
        out,
        r#"{{"t":{t},"estimate":{{"x":{},"y":{},"theta":{}}},"reference":{{"t":{t},"x":{},"y":0.0,"theta":0.0,"v":0.5,"omega":0.0}},"command":{{"v":{},"omega":{}}},"segment":"straight","fix":4,"control_step":{},"status":"ok","solve_us":{},"iterations":2}}"#,
        0.5 * t + 0.01,
        0.02 * (t * 0.3).sin(),
        0.01 * (t * 0.5).cos(),
        0.5 * t,
        0.5 + 0.01 * (t * 0.7).sin(),
        0.02 * (t * 0.9).cos(),
        seq.is_multiple_of(5),
        14.0 + (seq % 7) as f64
    );
}

fn telemetry(trial: i64, seqs: std::ops::Range<u64>) -> Message {
    use std::fmt::Write;
    let mut out = String::with_capacity(64 + 480 * (seqs.end - seqs.start) as usize);
    let _ = write!(out, r#"{{"type":"telemetry","trial_id":{trial},"samples":["#);
    for s in seqs {
        if !out.ends_with('[') {
            out.push(',');
        }
        let _ = write!(out, r#"{{"seq":{s},"record":"#);
        record(&mut out, s);
        out.push('}');
    }
    out.push_str("]}");
    Message::Text(out.into())
}

/// An `ack` from the server (other messages fail to parse as one).
#[derive(serde::Deserialize)]
struct Ack {
    #[serde(rename = "type")]
    kind: String,
    trial_id: i64,
    upto: u64,
}

fn live(trial: Option<i64>, progress: f64) -> Value {
    json!({"x": 0.0, "y": 0.0, "theta": 0.0, "fix": 4, "estop": false, "trial_id": trial, "progress": progress,
        "error": [0.0, 0.0, 0.0], "command": [0.0, 0.0], "reference": [0.0, 0.0], "solve_us": 0.0})
}

/// The live status a running agent sends every [`STATUS_PERIOD`].
fn status(trial: i64, seq: u64) -> Message {
    Message::Text(json!({"type": "status", "live": live(Some(trial), seq as f64 / 10_000.0), "trial": null}).to_string().into())
}

fn end_report(trial: i64, total: u64) -> Message {
    Message::Text(
        json!({"type": "status", "live": live(None, 1.0), "trial": {"trial_id": trial, "state": "completed", "total_samples": total, "reason": null}})
            .to_string()
            .into(),
    )
}

/// How often every link of the set-up sends an idle status (well within
/// the server's idle timeout, `aros_server::link::IDLE_TIMEOUT`).
const KEEPALIVE: Duration = Duration::from_secs(5);

/// An idle status on each of `links` when [`KEEPALIVE`] has passed since `last`.
async fn keep_alive(last: &mut Instant, links: impl Iterator<Item = &mut Ws>) {
    if last.elapsed() < KEEPALIVE {
        return;
    }
    *last = Instant::now();
    let idle = Message::Text(json!({"type": "status", "live": live(None, 0.0), "trial": null}).to_string().into());
    for ws in links {
        ws.send(idle.clone()).await.expect("send an idle status");
    }
}

/// The next message of `kind` within `secs`.
async fn until(ws: &mut Ws, kind: &str, secs: u64) -> Option<Value> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while let Ok(Some(Ok(m))) = tokio::time::timeout(deadline.saturating_duration_since(Instant::now()), ws.next()).await {
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(&t).unwrap_or(Value::Null);
            if v["type"] == kind {
                return Some(v);
            }
        }
    }
    None
}

/// What one agent saw.
#[derive(Default)]
struct AgentRun {
    sent: u64,
    acked: u64,
    /// Each acknowledged batch: when it was sent, its ack latency [ms].
    acks: Vec<(Instant, f64)>,
}

/// Sends until `stop`, keeping the ack latency of every batch.
async fn drive(mut ws: Ws, trial: i64, mode: Mode, in_step: bool, stop: Instant) -> (Ws, AgentRun) {
    let mut run = AgentRun::default();
    // (last seq of the batch, when it was sent)
    let mut outstanding: VecDeque<(u64, Instant)> = VecDeque::new();
    // Samples and statuses spread over their periods, as a fleet's agents
    // are not in step (`--in-step`: every agent's samples at once).
    let phase = (trial % 97) as f64 / 97.0;
    let mut next_send = Instant::now() + if in_step { Duration::ZERO } else { PERIOD.mul_f64(phase) };
    let mut next_status = Instant::now() + STATUS_PERIOD.mul_f64(phase);
    let on_ack = |text: &str, outstanding: &mut VecDeque<(u64, Instant)>, run: &mut AgentRun| {
        let Ok(Ack { kind, trial_id, upto }) = serde_json::from_str::<Ack>(text) else { return };
        if kind == "ack" && trial_id == trial {
            run.acked = run.acked.max(upto + 1);
            while outstanding.front().is_some_and(|&(last, _)| last <= upto) {
                let (_, at) = outstanding.pop_front().unwrap();
                run.acks.push((at, at.elapsed().as_secs_f64() * 1e3));
            }
        }
    };
    while Instant::now() < stop {
        let (n, may_send) = match mode {
            Mode::Flood => (FLOOD_BATCH, outstanding.len() < FLOOD_WINDOW),
            Mode::RealTime => (1, Instant::now() >= next_send),
        };
        if may_send {
            ws.send(telemetry(trial, run.sent..run.sent + n)).await.expect("send");
            run.sent += n;
            outstanding.push_back((run.sent - 1, Instant::now()));
            next_send += PERIOD;
            continue;
        }
        if mode == Mode::RealTime && Instant::now() >= next_status {
            ws.send(status(trial, run.sent)).await.expect("send status");
            next_status += STATUS_PERIOD;
            continue;
        }
        let wait = match mode {
            Mode::Flood => Duration::from_secs(10),
            Mode::RealTime => next_send.min(next_status).saturating_duration_since(Instant::now()),
        };
        match tokio::time::timeout(wait, ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => on_ack(&t, &mut outstanding, &mut run),
            Ok(Some(Ok(Message::Close(f)))) => panic!("the link of trial {trial} closed: {f:?}"),
            Ok(Some(Ok(_))) | Err(_) => {}
            Ok(None) | Ok(Some(Err(_))) => panic!("the link of trial {trial} closed"),
        }
    }
    // Drain: every sample acknowledged, then the end report.
    let deadline = Instant::now() + Duration::from_secs(60);
    while run.acked < run.sent && Instant::now() < deadline {
        if let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
            on_ack(&t, &mut outstanding, &mut run);
        }
    }
    ws.send(end_report(trial, run.sent)).await.expect("send end");
    (ws, run)
}

/// Polls `/api/v1/health` every 20 ms until `stop` and returns each
/// answer's latency [ms] (infinite for a failure). It runs on a thread and
/// runtime of its own: on the agents' runtime each poll would wait behind
/// up to a thousand agent tasks at every wake-up, and it would time the
/// benchmark's scheduler, not the server.
fn poll_health(port: u16, stop: Instant) -> std::thread::JoinHandle<Vec<f64>> {
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("the poller's runtime");
        rt.block_on(async move {
            let c = reqwest::Client::new();
            let mut out = Vec::new();
            while Instant::now() < stop {
                let t0 = Instant::now();
                let ok = c
                    .get(format!("http://127.0.0.1:{port}/api/v1/health"))
                    .timeout(Duration::from_secs(10))
                    .send()
                    .await
                    .is_ok_and(|r| r.status().is_success());
                out.push(if ok { t0.elapsed().as_secs_f64() * 1e3 } else { f64::INFINITY });
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            out
        })
    })
}

/// The e-stop's probe: its own thread and runtime (as [`poll_health`]),
/// at the server's priority, with its agent's socket registered there too,
/// so that neither its presses nor the frames it times wait on the load's
/// workers. It connects as `robot`'s agent at once (`connected` says when),
/// then, given the load's end on `go`, presses the e-stop every 50 ms until
/// then and returns each press's latency from the request to the `estop`
/// frame at the agent [ms] (infinite for one that never came within 5 s).
struct Probe {
    go: std::sync::mpsc::Sender<Instant>,
    connected: std::sync::mpsc::Receiver<()>,
    presses: std::thread::JoinHandle<Vec<f64>>,
}

fn probe_estops(port: u16, robot: i64, token: String, no_delay: bool) -> Probe {
    let (go, start) = std::sync::mpsc::channel::<Instant>();
    let (ready, connected) = std::sync::mpsc::channel();
    let presses = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("the probe's runtime");
        rt.block_on(async move {
            let mut ws = connect(port, &token, "probe", no_delay).await;
            let _ = ready.send(());
            // Nothing else runs on this runtime: waiting here holds up no one.
            let Ok(stop) = start.recv() else { return Vec::new() };
            let c = reqwest::Client::new();
            let url = |what: &str| format!("http://127.0.0.1:{port}/api/v1/robots/{robot}/{what}");
            let mut out = Vec::new();
            while Instant::now() < stop {
                let t0 = Instant::now();
                // The answer (which waits up to 1 s for the latch's store)
                // comes in the background: the frame at the agent is timed.
                let press = c.post(url("estop")).bearer_auth(TOKEN).timeout(Duration::from_secs(30)).send();
                tokio::spawn(press);
                let ms = match until(&mut ws, "estop", 5).await {
                    Some(_) => t0.elapsed().as_secs_f64() * 1e3,
                    None => f64::INFINITY,
                };
                if ms > 20.0 {
                    eprintln!(
                        "e-stop {} took {ms:.1} ms, {:.2} s before the load ended",
                        out.len() + 1,
                        stop.saturating_duration_since(Instant::now()).as_secs_f64()
                    );
                }
                out.push(ms);
                // The latch stays: each press is sent to the agent all the
                // same, and a release would wait on storage between presses.
                if out.len() % 20 == 0 {
                    let idle = Message::Text(json!({"type": "status", "live": live(None, 0.0), "trial": null}).to_string().into());
                    let _ = ws.send(idle).await;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            out
        })
    });
    Probe { go, connected, presses }
}

/// 32 clients signing in with wrong passwords until `stop`; returns how
/// many attempts were answered.
fn flood_sign_ins(port: u16, stop: Instant) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        aros_server::priority::lower_this_thread(LOAD_NICE.load(std::sync::atomic::Ordering::Relaxed));
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("the sign-in flood's runtime");
        rt.block_on(async move {
            let c = reqwest::Client::new();
            let tasks: Vec<_> = (0..32)
                .map(|i| {
                    let c = c.clone();
                    tokio::spawn(async move {
                        let mut n = 0u64;
                        while Instant::now() < stop {
                            let body = json!({"name": format!("nobody-{i}-{}", n % 50), "password": "not the password"});
                            let r = c.post(format!("http://127.0.0.1:{port}/api/v1/session")).json(&body).timeout(Duration::from_secs(30)).send().await;
                            n += u64::from(r.is_ok());
                        }
                        n
                    })
                })
                .collect();
            let mut total = 0;
            for t in tasks {
                total += t.await.unwrap_or(0);
            }
            total
        })
    })
}

/// Sends 4 MiB batches of `trial` (two unacknowledged at most) until `stop`.
async fn big_batches(mut ws: Ws, trial: i64, stop: Instant) -> Ws {
    const N: u64 = 8000;
    let (mut sent, mut acked) = (0u64, 0u64);
    while Instant::now() < stop {
        if sent < acked + 2 * N {
            ws.send(telemetry(trial, sent..sent + N)).await.expect("send a big batch");
            sent += N;
            continue;
        }
        if let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(1), ws.next()).await {
            if let Ok(Ack { kind, upto, .. }) = serde_json::from_str::<Ack>(&t) {
                if kind == "ack" {
                    acked = acked.max(upto + 1);
                }
            }
        }
    }
    ws
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

struct RowResult {
    samples_per_s: f64,
    ack_p50: f64,
    ack_p99: f64,
    health_p99: f64,
    /// The e-stop's latency to the agent [ms]: p50, p99, max.
    estop: [f64; 3],
    bytes_per_sample: f64,
    lost: u64,
    duplicated: u64,
}

/// The share of the machine's cores busy over `window`, from `/proc/stat`
/// (None where there is none).
fn busy(window: Duration) -> Option<f64> {
    let jiffies = || -> Option<(u64, u64)> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let cpu: Vec<u64> = stat.lines().next()?.split_whitespace().skip(1).filter_map(|f| f.parse().ok()).collect();
        // user nice system idle iowait irq softirq steal
        let idle = cpu.get(3)? + cpu.get(4).unwrap_or(&0);
        Some((cpu.iter().take(8).sum(), idle))
    };
    let (total0, idle0) = jiffies()?;
    std::thread::sleep(window);
    let (total1, idle1) = jiffies()?;
    let total = total1.saturating_sub(total0).max(1);
    Some(1.0 - idle1.saturating_sub(idle0) as f64 / total as f64)
}

/// Before a row: the dirty pages of the rows before it written out
/// (`sync`), then up to [`SETTLE`] for the machine to go idle. After a few
/// rows the kernel's writeback and memory reclaim can take 1.3 of the 2
/// cores with nothing of ours running, and the next row would measure
/// that. A machine still busy is reported on stderr.
fn settle(tag: &str) {
    let _ = std::process::Command::new("sync").status();
    let deadline = Instant::now() + SETTLE;
    let mut last = None;
    while Instant::now() < deadline {
        last = busy(Duration::from_millis(500));
        if last.is_none_or(|b| b < IDLE) {
            return;
        }
    }
    if let Some(b) = last {
        eprintln!("{tag}: the machine was still {:.0} % busy after {} s of waiting for it to go idle", b * 100.0, SETTLE.as_secs());
    }
}

/// Each 100 ms of the load, from its start: the acks of the batches sent
/// in it, their latency's p50, p99 and maximum, on stderr.
fn print_timeline(acks: &[(Instant, f64)], start: Instant) {
    let mut bins: std::collections::BTreeMap<u128, Vec<f64>> = Default::default();
    for (sent, ms) in acks {
        bins.entry(sent.saturating_duration_since(start).as_millis() / 100).or_default().push(*ms);
    }
    eprintln!("{:>7} {:>6} {:>10} {:>10} {:>10}", "sent s", "acks", "p50 ms", "p99 ms", "max ms");
    for (bin, mut ms) in bins {
        let n = ms.len();
        eprintln!(
            "{:>7.1} {n:>6} {:>10.1} {:>10.1} {:>10.1}",
            bin as f64 / 10.0,
            percentile(&mut ms, 0.5),
            percentile(&mut ms, 0.99),
            percentile(&mut ms, 1.0)
        );
    }
}

/// How long [`settle`] waits at most.
const SETTLE: Duration = Duration::from_secs(30);
/// Busy below this share of the cores counts as idle.
const IDLE: f64 = 0.1;

/// How the agents send, and what a row reports besides its figures.
#[derive(Debug, Clone, Copy)]
struct Options {
    /// Every agent's samples at once (`--in-step`).
    in_step: bool,
    /// The agents' sockets with Nagle's algorithm on (`--nagle`).
    nagle: bool,
    /// Each 100 ms of the load's ack latencies on stderr (`--timeline`).
    timeline: bool,
    /// Wrong sign-ins from 32 clients during the load (`--sign-in-flood`).
    sign_in_flood: bool,
    /// One more robot sending 4 MiB batches during the load (`--big-batches`).
    big_batches: bool,
}

async fn row(agents: usize, mode: Mode, seconds: f64, backend: Backend, opts: Options) -> RowResult {
    let tag = format!("{}-{agents}", if mode == Mode::Flood { "flood" } else { "rt" });
    tokio::task::block_in_place(|| settle(&tag));
    let server = start_server(&tag, backend).await;
    let port = server.port;
    let c = reqwest::Client::new();
    let (_, o) =
        call(&c, port, "POST", "/api/v1/orchards", Some(json!({"name": "bench", "rows": [{"y": 1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}]}))).await;
    let samples: Vec<Value> = (0..=250).map(|i| json!({"t": i as f64 * 0.04, "x": i as f64 * 0.02, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0})).collect();
    let (code, p) = call(&c, port, "POST", "/api/v1/paths", Some(json!({"name": "bench", "orchard_id": o["id"], "samples": samples}))).await;
    assert_eq!(code, 201, "{p}");
    let path = p["id"].as_i64().unwrap();
    // Robots, links and trials.
    // The set-up takes a while at 1000 agents (tens of seconds on a slow
    // machine); a link the server hears nothing from for its idle timeout
    // is closed, so every link sends an idle status each KEEPALIVE, as an
    // agent sends its status whether or not it runs a trial.
    let mut keepalive = Instant::now();
    let mut links = Vec::new();
    for i in 0..agents {
        let name = format!("bench-{i}");
        let (code, r) = call(&c, port, "POST", "/api/v1/robots", Some(json!({"name": name}))).await;
        assert_eq!(code, 201, "{r}");
        let ws = connect(port, r["token"].as_str().unwrap(), &name, aros_agent::agent::runtime::NO_DELAY && !opts.nagle).await;
        links.push((r["id"].as_i64().unwrap(), ws));
        keep_alive(&mut keepalive, links.iter_mut().map(|(_, ws)| ws)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut ready: Vec<(i64, Ws)> = Vec::new();
    let mut links = links.into_iter();
    while let Some((robot, mut ws)) = links.next() {
        let (code, t) = call(&c, port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "pd"}))).await;
        assert_eq!(code, 201, "{t}");
        until(&mut ws, "start_trial", 30).await.expect("start_trial reaches the agent");
        ready.push((t["id"].as_i64().unwrap(), ws));
        let waiting = links.as_mut_slice().iter_mut().map(|(_, ws)| ws);
        keep_alive(&mut keepalive, ready.iter_mut().map(|(_, ws)| ws).chain(waiting)).await;
    }
    // The e-stop's probe robot, and the big batches' robot, beside the fleet.
    let (code, r) = call(&c, port, "POST", "/api/v1/robots", Some(json!({"name": "probe"}))).await;
    assert_eq!(code, 201, "{r}");
    let probe = r["id"].as_i64().unwrap();
    let prober = probe_estops(port, probe, r["token"].as_str().unwrap().to_string(), aros_agent::agent::runtime::NO_DELAY && !opts.nagle);
    let connected = prober.connected;
    tokio::task::spawn_blocking(move || connected.recv_timeout(Duration::from_secs(60)).expect("the probe connects")).await.expect("the probe");
    let big = if opts.big_batches {
        let (code, r) = call(&c, port, "POST", "/api/v1/robots", Some(json!({"name": "big"}))).await;
        assert_eq!(code, 201, "{r}");
        let mut ws = connect(port, r["token"].as_str().unwrap(), "big", true).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
        let (code, t) = call(&c, port, "POST", "/api/v1/trials", Some(json!({"robot_id": r["id"], "path_id": path, "controller": "pd"}))).await;
        assert_eq!(code, 201, "{t}");
        until(&mut ws, "start_trial", 30).await.expect("start_trial reaches the big batches' agent");
        Some((t["id"].as_i64().unwrap(), ws))
    } else {
        None
    };
    tokio::time::sleep(Duration::from_millis(100)).await;
    // The load, with health polled and the e-stop pressed alongside.
    let started = Instant::now();
    let stop = started + Duration::from_secs_f64(seconds);
    let poller = poll_health(port, stop);
    prober.go.send(stop).expect("the probe waits for the load");
    let sign_ins = opts.sign_in_flood.then(|| flood_sign_ins(port, stop));
    let big = big.map(|(trial, ws)| tokio::spawn(big_batches(ws, trial, stop)));
    let tasks: Vec<_> = ready.into_iter().map(|(trial, ws)| tokio::spawn(async move { (trial, drive(ws, trial, mode, opts.in_step, stop).await) })).collect();
    let mut runs = Vec::new();
    for t in tasks {
        runs.push(t.await.expect("agent task"));
    }
    let elapsed = started.elapsed().as_secs_f64();
    let mut h = tokio::task::spawn_blocking(move || poller.join().expect("the health poller")).await.expect("the health poller");
    let presses = prober.presses;
    let mut estops = tokio::task::spawn_blocking(move || presses.join().expect("the e-stop probe")).await.expect("the e-stop probe");
    eprintln!("{tag}: {} e-stops pressed during the load", estops.len());
    if let Some(f) = sign_ins {
        let n = tokio::task::spawn_blocking(move || f.join().unwrap_or(0)).await.unwrap_or(0);
        eprintln!("{tag}: {n} wrong sign-ins answered during the load");
    }
    let _big = match big {
        Some(t) => Some(t.await.expect("the big batches' agent")),
        None => None,
    };
    // Nothing lost, nothing twice: every trial's stored count and ack.
    let (mut lost, mut duplicated, mut total, mut acks) = (0, 0, 0, Vec::new());
    for (trial, (ws, run)) in runs.iter_mut() {
        let _ = until(ws, "ended", 10).await;
        // Stored is what counts: poll (bounded) until the trial holds what was sent.
        let deadline = Instant::now() + Duration::from_secs(30);
        let stored = loop {
            let (_, t) = call(&c, port, "GET", &format!("/api/v1/trials/{trial}"), None).await;
            let stored = t["telemetry_samples"].as_u64().unwrap_or(0);
            if stored >= run.sent || Instant::now() > deadline {
                break stored;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        lost += run.sent.saturating_sub(stored);
        duplicated += stored.saturating_sub(run.sent);
        total += stored;
        acks.append(&mut run.acks);
    }
    if opts.timeline {
        print_timeline(&acks, started);
    }
    let mut lat: Vec<f64> = acks.iter().map(|a| a.1).collect();
    // The sealed trials' rows become compact blocks in the background: wait
    // (bounded) for that before measuring the disk.
    let deadline = Instant::now() + Duration::from_secs(120);
    for (trial, _) in runs.iter() {
        while Instant::now() < deadline {
            let (_, t) = call(&c, port, "GET", &format!("/api/v1/trials/{trial}"), None).await;
            if t["telemetry_compacted"] == json!(true) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
    drop(runs);
    // Bytes on disk per sample, after a checkpoint, with the server stopped.
    drop(c);
    let db = server.db.clone();
    let mut child = server;
    let _ = child.child.kill();
    let _ = child.child.wait();
    let bytes = match backend {
        Backend::Sqlite => disk_bytes(std::path::Path::new(&db)).await,
        Backend::Postgres => pg_bytes(&db).await,
    };
    RowResult {
        samples_per_s: total as f64 / elapsed,
        ack_p50: percentile(&mut lat, 0.5),
        ack_p99: percentile(&mut lat, 0.99),
        health_p99: percentile(&mut h, 0.99),
        estop: [percentile(&mut estops, 0.5), percentile(&mut estops, 0.99), percentile(&mut estops, 1.0)],
        bytes_per_sample: bytes as f64 / total.max(1) as f64,
        lost,
        duplicated,
    }
}

async fn disk_bytes(db: &std::path::Path) -> u64 {
    use sqlx::ConnectOptions;
    let mut conn = sqlx::sqlite::SqliteConnectOptions::new().filename(db).connect().await.expect("opens the bench database");
    let _ = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&mut conn).await;
    let (pages,): (i64,) = sqlx::query_as("PRAGMA page_count").fetch_one(&mut conn).await.unwrap();
    let (free,): (i64,) = sqlx::query_as("PRAGMA freelist_count").fetch_one(&mut conn).await.unwrap();
    let (size,): (i64,) = sqlx::query_as("PRAGMA page_size").fetch_one(&mut conn).await.unwrap();
    ((pages - free) * size) as u64
}

/// The telemetry tables' size on PostgreSQL, with their indexes and TOAST.
async fn pg_bytes(url: &str) -> u64 {
    sqlx::any::install_default_drivers();
    let pool = sqlx::any::AnyPoolOptions::new().max_connections(1).connect(url).await.expect("opens the bench database");
    let _ = sqlx::query("VACUUM telemetry, telemetry_blocks").execute(&pool).await;
    let (n,): (i64,) = sqlx::query_as("SELECT CAST(pg_total_relation_size('telemetry') + pg_total_relation_size('telemetry_blocks') AS BIGINT)")
        .fetch_one(&pool)
        .await
        .unwrap();
    n as u64
}

/// How many nice steps the load runs below the server (`--load-nice`).
static LOAD_NICE: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// Stops the benchmark on a bad argument, naming it.
fn usage(problem: &str) -> ! {
    eprintln!("ingest bench: {problem}");
    std::process::exit(2)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let quick = args.iter().any(|a| a == "--quick");
    let opts = Options {
        in_step: args.iter().any(|a| a == "--in-step"),
        nagle: args.iter().any(|a| a == "--nagle"),
        timeline: args.iter().any(|a| a == "--timeline"),
        sign_in_flood: args.iter().any(|a| a == "--sign-in-flood"),
        big_batches: args.iter().any(|a| a == "--big-batches"),
    };
    let seconds =
        args.iter().position(|a| a == "--seconds").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(if quick { 3.0 } else { 10.0 });
    let mut rows: Vec<(Mode, usize)> = args
        .iter()
        .filter_map(|a| {
            let (m, n) = a.split_once(':')?;
            let mode = match m {
                "flood" => Mode::Flood,
                "rt" => Mode::RealTime,
                _ => return None,
            };
            Some((mode, n.parse().ok()?))
        })
        .collect();
    if rows.is_empty() {
        rows = vec![(Mode::Flood, 1), (Mode::Flood, 10), (Mode::Flood, 100), (Mode::RealTime, 100), (Mode::RealTime, 1000)];
        if quick {
            rows = vec![(Mode::Flood, 1), (Mode::Flood, 10), (Mode::RealTime, 100)];
        }
    }
    // `--load-nice N`: the load (the agents, the sign-in flood, the big
    // batches) runs N nice steps below the server, PostgreSQL and the
    // probes, standing for machines elsewhere: on the field the robots and
    // an attacker do not share the server's cores.
    let load_nice: i32 = args
        .iter()
        .position(|a| a == "--load-nice")
        .map_or(0, |i| args.get(i + 1).and_then(|s| s.parse().ok()).filter(|n| (0..=19).contains(n)).unwrap_or_else(|| usage("--load-nice takes 0 to 19")));
    LOAD_NICE.store(load_nice, std::sync::atomic::Ordering::Relaxed);
    let rt =
        tokio::runtime::Builder::new_multi_thread().on_thread_start(move || aros_server::priority::lower_this_thread(load_nice)).enable_all().build().unwrap();
    let postgres = std::env::var(aros_server::store::db::TEST_POSTGRES).is_ok();
    let backends: &[Backend] = match args.iter().position(|a| a == "--backend").and_then(|i| args.get(i + 1)).map(String::as_str) {
        Some("sqlite") => &[Backend::Sqlite],
        Some("postgres") if postgres => &[Backend::Postgres],
        Some("postgres") => usage(&format!("--backend postgres needs {} (scripts/postgres.sh start DIR sets it)", aros_server::store::db::TEST_POSTGRES)),
        Some(other) => usage(&format!("--backend `{other}`: sqlite or postgres")),
        None if postgres => &[Backend::Sqlite, Backend::Postgres],
        None => &[Backend::Sqlite],
    };
    println!("AROS ingest benchmark: {} on 127.0.0.1, {backends:?}, link protocol v1 over WebSocket,", server_binary().display());
    println!("{seconds} s of load per row. flood: batches of {FLOOD_BATCH}, at most {FLOOD_WINDOW} unacknowledged; rt: one sample every 40 ms and a status every 250 ms per agent.\n");
    println!(
        "{:<10} {:<8} {:>6} {:>11} {:>11} {:>11} {:>14} {:>24} {:>13} {:>5} {:>5}",
        "backend", "mode", "agents", "samples/s", "ack p50 ms", "ack p99 ms", "health p99 ms", "e-stop p50/p99/max ms", "bytes/sample", "lost", "dup"
    );
    for (mode, agents) in rows {
        for &backend in backends {
            let r = rt.block_on(row(agents, mode, seconds, backend, opts));
            println!(
                "{:<10} {:<8} {agents:>6} {:>11.0} {:>11.1} {:>11.1} {:>14.1} {:>24} {:>13.0} {:>5} {:>5}",
                if backend == Backend::Sqlite { "sqlite" } else { "postgres" },
                if mode == Mode::Flood { "flood" } else { "rt 25 Hz" },
                r.samples_per_s,
                r.ack_p50,
                r.ack_p99,
                r.health_p99,
                format!("{:.1} / {:.1} / {:.1}", r.estop[0], r.estop[1], r.estop[2]),
                r.bytes_per_sample,
                r.lost,
                r.duplicated
            );
        }
    }
}
