//! The fleet end to end, with real processes on loopback: `aros-server`
//! with a temporary SQLite file, its demo agents, and a separate
//! `aros-agent run` process. Trials started through the REST API run
//! onboard; e-stop; SIGKILL of the server mid-trial; link outages.
//! Every wait is bounded.

mod common;

use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::orchard::{Orchard, Path, PathSpec};
use aros_agent::trial::{run_trial_on, TrialConfig};
use common::*;
use serde_json::{json, Value};
use std::time::{Duration, Instant};

async fn csv_seqs(port: u16, trial: i64) -> Vec<(u64, f64)> {
    telemetry_csv(port, trial)
        .await
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[1].parse().unwrap())
        })
        .collect()
}

fn short_path() -> Path {
    Path::orchard(&Orchard::simcoe(), &PathSpec { target_duration: 300.0, ..Default::default() })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trial_via_rest_runs_onboard_and_matches_the_agents_own_metrics() {
    let dir = temp_dir("rest");
    let port = free_port();
    let _s = server(&dir.join("aros.db"), port, 2, 200.0);
    let robots =
        wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| v.as_array().is_some_and(|a| a.len() == 2 && a.iter().all(|r| r["link"] == "online")))
            .await;
    let robot = robots[0]["id"].as_i64().unwrap();
    let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).unwrap()["id"].as_i64().unwrap();
    // A limit above what the platform can do is refused for a real robot, by name.
    let (code, e) =
        call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": short, "controller": "pd", "params": {"limits": {"v_max": 5000.0}}})))
            .await;
    assert_eq!(code, 422, "{e}");
    assert!(e["message"].as_str().unwrap().contains("limits.v_max"), "{e}");
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": short, "controller": "clf", "seed": 3})).await;
    let id = t["id"].as_i64().unwrap();
    // A second trial on the same robot is refused while it runs.
    let (code, _) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": short, "controller": "pd"}))).await;
    assert_eq!(code, 409);
    let done = wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let local = run_trial_on(
        &TrialConfig { controller: ControllerParams::default_for(ControllerKind::Clf), seed: 3, ..Default::default() },
        &short_path(),
        &mut |_| {},
    )
    .unwrap();
    // The server's metrics, from stored telemetry, are the run's: the same
    // as a local run from the path's start, up to the robot's own estimate
    // of where it stood.
    assert_metrics_close(&done["metrics"], &serde_json::to_value(local.metrics).unwrap(), 0.02);
    let seqs = csv_seqs(port, id).await;
    assert_eq!(seqs.iter().map(|s| s.0).collect::<Vec<_>>(), (0..local.records.len() as u64).collect::<Vec<_>>());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estop_stops_the_run_and_latches_until_released() {
    let dir = temp_dir("estop");
    let port = free_port();
    let _s = server(&dir.join("aros.db"), port, 1, 50.0);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| v[0]["link"] == "online").await;
    let robot = robots[0]["id"].as_i64().unwrap();
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": 1, "controller": "pd"})).await;
    let id = t["id"].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["status"]["progress"].as_f64().unwrap_or(0.0) > 0.02).await;
    let (code, r) = call(port, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!((code, r["estop"].as_bool()), (200, Some(true)));
    let done = wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(90), |v| v["status"] != "running" && v["status"] != "queued").await;
    assert_eq!(done["status"], "stopped", "{done}");
    assert!(done["error"].as_str().unwrap_or("").contains("e-stop"));
    // The motors were commanded zero from the e-stop on: the last record's command is 0.
    let text = telemetry_csv(port, id).await;
    let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
    assert_eq!((last[13], last[14]), ("0.0000", "0.0000"), "{text:.200}");
    let (code, _) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": 2, "controller": "pd"}))).await;
    assert_eq!(code, 409, "an e-stopped robot refuses trials");
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 200);
    // Released, but stopped metres down path 1: not at path 2's start.
    let (code, e) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": 2, "controller": "pd"}))).await;
    assert_eq!((code, e["error"].as_str()), (409, Some("not_ready")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("from the path's start (limit 0.5 m)"), "{e}");
    let pos = e["readiness"]["checks"].as_array().unwrap().iter().find(|c| c["check"] == "start_position").unwrap().clone();
    assert!(pos["pass"] == false && pos["value"].as_f64().unwrap() > 1.0, "{pos}");
    // Forced, it starts, and the audit log says so.
    let (code, t2) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": 2, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 201, "{t2}");
    let (_, log) = call(port, "GET", "/api/v1/audit", None).await;
    let forced = log.as_array().unwrap().iter().find(|a| a["action"] == "trial_force").expect("a trial_force entry").clone();
    assert_eq!(forced["trial_id"], t2["id"]);
    assert!(forced["detail"].as_str().unwrap().contains("from the path's start"), "{forced}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_and_link_outage_lose_no_telemetry_and_duplicate_none() {
    let dir = temp_dir("kill");
    let db = dir.join("aros.db");
    let port = free_port();
    let mut srv = server(&db, port, 0, 1.0);
    let (code, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": "field-1"}))).await;
    assert_eq!(code, 201);
    let robot = r["id"].as_i64().unwrap();
    let (_, o) = call(port, "POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": Orchard::simcoe().rows}))).await;
    let (code, p) = call(port, "POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 300.0}}))).await;
    assert_eq!(code, 201, "{p}");
    let _agent = external_agent(port, r["token"].as_str().unwrap(), &dir.join("spool"), "40");
    wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": p["id"], "controller": "smc", "seed": 9})).await;
    let id = t["id"].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(20), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 200).await;
    // SIGKILL the server mid-trial; the agent keeps driving and spools.
    srv.0.kill().unwrap();
    srv.0.wait().unwrap();
    tokio::time::sleep(Duration::from_secs(2)).await;
    srv = server(&db, port, 0, 1.0);
    // A second outage: kill again shortly after the agent is back.
    wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(30), |v| v["link"] == "online").await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    srv.0.kill().unwrap();
    srv.0.wait().unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let _srv = server(&db, port, 0, 1.0);
    assert_completed_as_uninterrupted(port, id, ControllerKind::Smc, 9, Duration::from_secs(120)).await;
}

/// Waits for trial `id` to end, then checks it `completed` with every
/// sample of an uninterrupted local run of `kind` with `seed` on the short
/// path, once each, in order, and with that run's metrics.
async fn assert_completed_as_uninterrupted(port: u16, id: i64, kind: ControllerKind, seed: u64, timeout: Duration) {
    let done = wait_for(port, &format!("/api/v1/trials/{id}"), timeout, |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let local = run_trial_on(&TrialConfig { controller: ControllerParams::default_for(kind), seed, ..Default::default() }, &short_path(), &mut |_| {}).unwrap();
    let seqs = csv_seqs(port, id).await;
    assert_eq!(seqs.len(), local.records.len(), "no sample lost, none duplicated");
    assert!(seqs.iter().enumerate().all(|(i, s)| s.0 == i as u64), "no gap");
    assert!(seqs.windows(2).all(|w| w[1].1 > w[0].1), "time increases");
    assert_metrics_close(&done["metrics"], &serde_json::to_value(local.metrics).unwrap(), 0.02);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_stream_pushes_robot_status_and_refuses_without_a_token() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let dir = temp_dir("live");
    let port = free_port();
    let _s = server(&dir.join("aros.db"), port, 1, 50.0);
    wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| v[0]["link"] == "online").await;
    // A token in the URL is not a credential; a first message with a wrong
    // token closes the socket (4001), one with the operator token streams.
    let url = format!("ws://127.0.0.1:{port}/api/v1/live");
    let (mut refused, _) = tokio_tungstenite::connect_async(format!("{url}?token={TOKEN}")).await.unwrap();
    refused.send(Message::Text(json!({"type": "auth", "token": "aros_op_wrong"}).to_string().into())).await.unwrap();
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = refused.next().await {
            match m {
                Message::Close(f) => return f.map(|f| u16::from(f.code)),
                Message::Text(t) => panic!("an unauthenticated socket got an event: {t}"),
                _ => {}
            }
        }
        None
    })
    .await
    .expect("a refused socket is closed");
    assert_eq!(closed, Some(4001));
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    ws.send(Message::Text(json!({"type": "auth", "token": TOKEN}).to_string().into())).await.unwrap();
    start_when_ready(port, json!({"robot_id": 1, "path_id": 2, "controller": "pd"})).await;
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut saw_progress = false;
    while Instant::now() < deadline && !saw_progress {
        let Ok(Some(Ok(msg))) = tokio::time::timeout(Duration::from_secs(5), ws.next()).await else { break };
        let Ok(text) = msg.to_text() else { continue };
        let v: Value = serde_json::from_str(text).unwrap();
        if v["type"] == "status" && v["live"]["trial_id"].is_i64() && v["live"]["progress"].as_f64().unwrap_or(0.0) > 0.0 {
            assert!(v["live"]["x"].is_number() && v["live"]["fix"].is_number() && v["live"]["error"].is_array());
            saw_progress = true;
        }
    }
    assert!(saw_progress, "the live stream pushed no trial progress");
}

/// Ten SIGKILLs of the server and ten of the agent, alternating, in one
/// trial. The agent resumes its trial after each restart (the simulated
/// world replays to its last spooled sample), and reconnects within 1–2 s
/// after each server restart (the backoff resets after a healthy session).
/// The trial ends `completed` with every sample once, and its metrics equal
/// an uninterrupted run's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ten_server_and_ten_agent_kills_in_one_trial_lose_and_duplicate_nothing() {
    let dir = temp_dir("kill20");
    let db = dir.join("aros.db");
    let spool = dir.join("spool");
    let port = free_port();
    let mut srv = server(&db, port, 0, 1.0);
    let (code, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": "field-1"}))).await;
    assert_eq!(code, 201);
    let robot = r["id"].as_i64().unwrap();
    let token = r["token"].as_str().unwrap().to_string();
    let (_, o) = call(port, "POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": Orchard::simcoe().rows}))).await;
    let (code, p) = call(port, "POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 300.0}}))).await;
    assert_eq!(code, 201, "{p}");
    let mut agent = external_agent(port, &token, &spool, "8");
    wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": p["id"], "controller": "smc", "seed": 9})).await;
    let id = t["id"].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(20), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 100).await;
    for round in 0..10 {
        srv.0.kill().unwrap();
        srv.0.wait().unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        srv = server(&db, port, 0, 1.0);
        // Back online within 5 s: the backoff was reset by the healthy session.
        wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(5), |v| v["link"] == "online").await;
        tokio::time::sleep(Duration::from_millis(400)).await;
        agent.0.kill().unwrap();
        agent.0.wait().unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        agent = external_agent(port, &token, &spool, "8");
        let v = wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;
        let (_, t) = call(port, "GET", &format!("/api/v1/trials/{id}"), None).await;
        assert!(matches!(t["status"].as_str(), Some("running" | "completed")), "round {round}: {t} {v}");
        tokio::time::sleep(Duration::from_millis(600)).await;
    }
    assert_completed_as_uninterrupted(port, id, ControllerKind::Smc, 9, Duration::from_secs(180)).await;
    // The raw record rode with the samples through every kill: one command
    // published per sample, and the sensors at their rates, none doubled.
    let url = format!("http://127.0.0.1:{port}/api/v1/trials/{id}/telemetry?format=mcap");
    let bytes = reqwest::Client::new().get(url).bearer_auth(TOKEN).send().await.unwrap().bytes().await.unwrap();
    let mut count = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *count.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    let n = count["/aros/record"];
    assert_eq!(count["/cmd_vel"], n, "{count:?}");
    let near = |topic: &str, per_sample: f64| (count[topic] as f64 - per_sample * n as f64).abs() <= 3.0;
    assert!(near("/odom", 14.0 / 25.0) && near("/imu/data", 14.0 / 25.0) && near("/nmea_sentence", 0.2), "{n} samples: {count:?}");
    // The spool is empty once everything is acknowledged.
    let deadline = Instant::now() + Duration::from_secs(10);
    while std::fs::read_dir(&spool).map(|d| d.count()).unwrap_or(0) > 0 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let left: Vec<_> = std::fs::read_dir(&spool).map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name()).collect()).unwrap_or_default();
    assert!(left.is_empty(), "the spool is cleaned once the trial is acknowledged: {left:?}");
    drop(agent);
}

/// Demo agents die with the server. At the next start each reconciles: its
/// trial ends `interrupted` with every spooled sample delivered, and the
/// robot takes a new trial at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_crash_interrupts_demo_trials_and_frees_the_robots() {
    let dir = temp_dir("demo-crash");
    let db = dir.join("aros.db");
    let port = free_port();
    let mut srv = server(&db, port, 1, 20.0);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| v[0]["link"] == "online").await;
    let robot = robots[0]["id"].as_i64().unwrap();
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": 2, "controller": "pd"})).await;
    let id = t["id"].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(20), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 200).await;
    srv.0.kill().unwrap();
    srv.0.wait().unwrap();
    let _srv = server(&db, port, 1, 20.0);
    let deadline = Instant::now() + Duration::from_secs(90);
    let done = loop {
        let (_, v) = call(port, "GET", &format!("/api/v1/trials/{id}"), None).await;
        if v["status"] != "running" && v["status"] != "queued" || Instant::now() > deadline {
            break v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let log = std::fs::read_to_string(db.with_extension("log")).unwrap_or_default();
    let (_, robots) = call(port, "GET", "/api/v1/robots", None).await;
    assert_eq!(done["status"], "interrupted", "{done}\nrobots: {robots}\nserver stderr:\n{log}");
    assert!(done["error"].as_str().unwrap_or("").contains("restarted"), "{done}");
    let seqs = csv_seqs(port, id).await;
    assert!(seqs.len() > 200 && seqs.iter().enumerate().all(|(i, s)| s.0 == i as u64), "every spooled sample, once, in order");
    wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| v[0]["link"] == "online").await;
    // The restarted demo agent is parked at its pose again, at path 2's
    // start, and free: a new trial is accepted (start_when_ready asserts 201).
    start_when_ready(port, json!({"robot_id": robot, "path_id": 2, "controller": "pd"})).await;
}

/// The true pose (x, y, θ) of a trial's last stored sample, from its CSV.
async fn last_truth(port: u16, trial: i64) -> (f64, f64, f64) {
    let text = telemetry_csv(port, trial).await;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let last: Vec<&str> = lines.last().unwrap().split(',').collect();
    let col = |name: &str| last[header.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();
    (col("x"), col("y"), col("theta"))
}

/// The field day's start on the mock robot: parked 6 m down the lane and
/// turned 90° from the path's start, the trial is refused naming its pose;
/// go-to-start drives it there (the robot's true pose ends within the
/// tolerances), and the trial then starts and completes. A start walled in
/// by trees is refused with the reason.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_parked_in_a_lane_is_refused_driven_to_the_start_and_then_runs_its_trial() {
    let dir = temp_dir("approach");
    let port = free_port();
    let _srv = server(&dir.join("aros.db"), port, 0, 1.0);
    let (code, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": "field-1"}))).await;
    assert_eq!(code, 201);
    let robot = r["id"].as_i64().unwrap();
    let (_, o) = call(port, "POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": Orchard::simcoe().rows}))).await;
    let (code, p) = call(port, "POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 60.0}}))).await;
    assert_eq!(code, 201, "{p}");
    let path = p["id"].as_i64().unwrap();
    let _agent = external_agent_with(port, r["token"].as_str().unwrap(), &dir.join("spool"), "10", &["--initial-pose", "6,0,1.5708"]);
    // Localized while idle: its RTK fix holds, its pose is on the Fleet page.
    let ready = wait_for(port, &format!("/api/v1/robots/{robot}/readiness?path_id={path}"), Duration::from_secs(30), |v| {
        v["checks"].as_array().is_some_and(|c| c.iter().any(|c| c["check"] == "rtk_fix" && c["pass"] == true))
    })
    .await;
    assert_eq!(ready["ready"], false, "{ready}");
    let (code, e) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": path, "controller": "nmpc"}))).await;
    assert_eq!((code, e["error"].as_str()), (409, Some("not_ready")), "{e}");
    let msg = e["message"].as_str().unwrap();
    assert!(msg.contains("m from the path's start (limit 0.5 m)") && msg.contains("° from the path's start (limit 15°)"), "{msg}");
    let value = |check: &str| e["readiness"]["checks"].as_array().unwrap().iter().find(|c| c["check"] == check).unwrap()["value"].as_f64().unwrap();
    assert!((value("start_position") - 6.0).abs() < 0.2 && (value("start_heading") - 90.0).abs() < 5.0, "{e}");
    // Drive to the start.
    let (code, a) = call(port, "POST", &format!("/api/v1/robots/{robot}/go-to-start"), Some(json!({"path_id": path}))).await;
    assert_eq!(code, 201, "{a}");
    assert_eq!(a["kind"], "approach", "{a}");
    assert_eq!(a["config"]["approach_to"], path);
    let approach = a["id"].as_i64().unwrap();
    let done = wait_for(port, &format!("/api/v1/trials/{approach}"), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let (x, y, th) = last_truth(port, approach).await;
    let d = x.hypot(y);
    assert!(d <= 0.5 && aros_agent::geometry::wrap_angle(th).abs().to_degrees() <= 15.0, "the base's truth ended at ({x:.3}, {y:.3}, {th:.3})");
    eprintln!(
        "approach from (6, 0, 90°): {} s, true final error {d:.3} m, {:.1}°",
        done["metrics"]["duration_s"],
        aros_agent::geometry::wrap_angle(th).to_degrees()
    );
    // Ready now; the trial runs from there.
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": path, "controller": "nmpc"})).await;
    let done = wait_for(port, &format!("/api/v1/trials/{}", t["id"]), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");

    // A start in a pen of trunks: no curve reaches it, and the refusal says so.
    // A wall across is trees of one each (a row of one tree: 1 cm long).
    let tree = |x: f64, y: f64| json!({"y": y, "x_start": x, "x_end": x + 0.01, "spacing": 1.0});
    let mut rows = vec![json!({"y": -1.5, "x_start": 47.0, "x_end": 53.0, "spacing": 1.0}), json!({"y": 1.5, "x_start": 47.0, "x_end": 53.0, "spacing": 1.0})];
    for i in 0..=30 {
        rows.extend([tree(47.0, -1.5 + 0.1 * i as f64), tree(53.0, -1.5 + 0.1 * i as f64)]);
    }
    let (code, pen) = call(port, "POST", "/api/v1/orchards", Some(json!({"name": "pen", "rows": rows}))).await;
    assert_eq!(code, 201, "{pen}");
    let samples: Vec<Value> =
        (0..=50).map(|i| json!({"t": i as f64 * 0.04, "x": 49.0 + i as f64 * 0.02, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0})).collect();
    let (code, penned) = call(port, "POST", "/api/v1/paths", Some(json!({"name": "penned", "orchard_id": pen["id"], "samples": samples}))).await;
    assert_eq!(code, 201, "{penned}");
    let (code, e) = call(port, "POST", &format!("/api/v1/robots/{robot}/go-to-start"), Some(json!({"path_id": penned["id"]}))).await;
    assert_eq!(code, 409, "{e}");
    assert!(e["message"].as_str().unwrap().contains("crosses the trees") && e["message"].as_str().unwrap().contains("teleoperate"), "{e}");
}
