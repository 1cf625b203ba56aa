//! A real PostgreSQL stopped in the middle of a robot trial: the server
//! and an `aros-agent run` process on a cluster of the test's own
//! (`scripts/postgres.sh`), which the test stops and starts again. While
//! it is down the e-stop still reaches the robot and readiness says 503;
//! once it is back the latch is stored, the agent's telemetry that the
//! server could not store is sent again on the same link, and the trial
//! ends with every sample stored exactly once.
//!
//! Needs Debian's postgresql (scripts/test.sh installs it): ignored by a
//! plain `cargo test`, run by the test script's PostgreSQL pass.

mod common;

use common::*;
use serde_json::{json, Value};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `scripts/postgres.sh CMD DIR`; the URL for `start`.
fn pg(cmd: &str, dir: &std::path::Path) -> String {
    let out = Command::new("bash")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/postgres.sh"))
        .args([cmd, dir.to_str().unwrap()])
        .stderr(Stdio::inherit())
        .output()
        .expect("scripts/postgres.sh runs");
    assert!(out.status.success(), "scripts/postgres.sh {cmd} failed");
    let text = String::from_utf8_lossy(&out.stdout);
    text.trim().strip_prefix("export AROS_TEST_POSTGRES=").unwrap_or("").to_string()
}

async fn get(port: u16, path: &str) -> (u16, Value) {
    call(port, "GET", path, None).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs Debian's postgresql: run by scripts/test.sh's PostgreSQL pass"]
async fn postgresql_stopped_mid_trial_loses_no_sample_and_never_blocks_the_e_stop() {
    let dir = temp_dir("pg-outage");
    let cluster = dir.join("pg");
    let url = pg("start", &cluster);
    assert!(url.starts_with("postgres://"), "{url}");
    struct Stop(std::path::PathBuf);
    impl Drop for Stop {
        fn drop(&mut self) {
            let _ = pg("stop", &self.0);
        }
    }
    let _stop = Stop(cluster.clone());
    let port = free_port();
    let _srv = server_on(&url, &dir.join("aros.db"), port, 1.0, &["--demo", "--demo-robots", "0"]);
    let (code, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": "field-1"}))).await;
    assert_eq!(code, 201, "{r}");
    let robot = r["id"].as_i64().unwrap();
    let _agent = external_agent(port, r["token"].as_str().unwrap(), &dir.join("spool"), "10");
    wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(30), |v| v["link"] == "online").await;
    // The demo's orchard and paths are made just after the server listens.
    let paths = wait_for(port, "/api/v1/paths", Duration::from_secs(30), |v| v.as_array().is_some_and(|a| a.len() >= 2)).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["duration_s"].as_f64().unwrap() < 400.0).unwrap()["id"].as_i64().unwrap();
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": short, "controller": "pd"})).await;
    let id = t["id"].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(30), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 100).await;

    // PostgreSQL goes away mid-trial (a fast shutdown: every connection cut).
    pg("stop", &cluster);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let (code, ready) = get(port, "/api/v1/health/ready").await;
    assert_eq!(code, 503, "readiness with the database down: {ready}");
    assert_eq!(ready["database_ok"], false, "{ready}");
    // The e-stop reaches the robot all the same, answered within seconds.
    let t0 = Instant::now();
    let (code, e) = call(port, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!(code, 200, "{e}");
    assert_eq!(e["delivered"], true, "{e}");
    assert_eq!(e["stored"], false, "the latch waits for the database: {e}");
    assert!(t0.elapsed() < Duration::from_secs(3), "the e-stop took {:?}", t0.elapsed());
    // A release must not go through before the latch is stored.
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 503, "a release is refused while the latch is not stored");
    tokio::time::sleep(Duration::from_secs(2)).await;

    // Back: the latch is stored, and the trial (ended by the e-stop) has
    // every sample the agent recorded, each once.
    pg("resume", &cluster);
    let robot_row = wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(30), |v| v["estop"] == true).await;
    assert_eq!(robot_row["estop"], true);
    let done = wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(60), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "stopped", "{done}");
    let csv = telemetry_csv(port, id).await;
    let seqs: Vec<u64> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert!(seqs.len() as u64 > 100, "{} samples", seqs.len());
    assert!(seqs.iter().enumerate().all(|(i, s)| *s == i as u64), "samples 0..n, each once");
    assert_eq!(done["telemetry_samples"].as_u64(), Some(seqs.len() as u64));
    let (code, ready) = get(port, "/api/v1/health/ready").await;
    assert_eq!(code, 200, "ready again: {ready}");
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 200);
}
