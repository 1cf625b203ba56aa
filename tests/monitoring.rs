//! `/metrics` and robot health, with real processes on loopback:
//! `aros-server --demo` with one simulated robot and `--metrics-listen`.
//! The exposition is read by Prometheus' own Python client's parser
//! (`prometheus_client` from PyPI; the test script installs it and sets
//! `AROS_PROM_PYTHON`), so what a Prometheus server would scrape is what is
//! checked: every family typed, every name `aros_…` and in Prometheus' naming
//! rules, counters moving when a trial runs. The robot's health is in its
//! status: battery (the simulated pack), CPU, memory, disk, spool, RTT.

mod common;

use common::*;
use serde_json::{json, Value};
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The exposition as prometheus_client parses it: one object per sample.
fn parse(text: &str) -> Vec<Value> {
    let python = std::env::var("AROS_PROM_PYTHON").expect("AROS_PROM_PYTHON: a Python with prometheus_client (scripts/test.sh sets it)");
    let script = r#"
import json, sys
from prometheus_client.parser import text_string_to_metric_families
out = []
for fam in text_string_to_metric_families(sys.stdin.read()):
    for s in fam.samples:
        out.append({"family": fam.name, "type": fam.type, "unit": fam.unit, "name": s.name, "labels": s.labels, "value": s.value})
print(json.dumps(out))
"#;
    let mut child = Command::new(python).args(["-c", script]).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "prometheus_client refused the exposition: {}\n{text}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap()
}

/// The sum of the samples named `name` whose labels include `labels`.
fn value(samples: &[Value], name: &str, labels: &[(&str, &str)]) -> f64 {
    samples.iter().filter(|s| s["name"] == name && labels.iter().all(|(k, v)| s["labels"][*k] == *v)).map(|s| s["value"].as_f64().unwrap()).sum()
}

async fn scrape(port: u16) -> String {
    reqwest::get(format!("http://127.0.0.1:{port}/metrics")).await.unwrap().text().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs prometheus_client (AROS_PROM_PYTHON); scripts/test.sh runs it"]
async fn metrics_parse_and_move_when_a_trial_runs_and_health_is_reported() {
    let dir = temp_dir("metrics");
    let port = free_port();
    let metrics_port = free_port();
    let listen = format!("127.0.0.1:{metrics_port}");
    let _s = server_with(&dir.join("aros.db"), port, 200.0, &["--demo", "--demo-robots", "1", "--metrics-listen", &listen]);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(20), |v| {
        v.as_array().is_some_and(|a| a.len() == 1 && a[0]["link"] == "online" && a[0]["status"]["health"]["battery"].is_object())
    })
    .await;
    let robot = &robots[0];
    // Health in the status, each figure plausible.
    let h = &robot["status"]["health"];
    let battery = h["battery"]["percentage"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&battery), "{h}");
    assert!(h["cpu_load"].as_f64().is_some_and(|l| l >= 0.0), "{h}");
    assert!(h["memory_used_bytes"].as_u64().unwrap() < h["memory_total_bytes"].as_u64().unwrap(), "{h}");
    assert!(h["disk_free_bytes"].as_u64().is_some_and(|f| f > 0), "{h}");
    assert!(h["spool_samples"].is_u64() && h["spool_bytes"].is_u64(), "{h}");
    let with_rtt =
        wait_for(port, &format!("/api/v1/robots/{}", robot["id"]), Duration::from_secs(10), |v| v["status"]["health"]["link_rtt_s"].is_number()).await;
    let rtt = with_rtt["status"]["health"]["link_rtt_s"].as_f64().unwrap();
    assert!(rtt > 0.0 && rtt < 1.0, "a loopback round trip: {rtt} s");

    // On the main listener /metrics needs an admin; on --metrics-listen it does not.
    let anonymous = reqwest::get(format!("http://127.0.0.1:{port}/metrics")).await.unwrap();
    assert_eq!(anonymous.status().as_u16(), 401);
    let (code, _) = call(port, "GET", "/metrics", None).await;
    assert_eq!(code, 200);
    let before = parse(&scrape(metrics_port).await);
    for s in &before {
        let family = s["family"].as_str().unwrap();
        assert!(family.starts_with("aros_"), "{s}");
        assert!(family.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'), "{s}");
        assert_ne!(s["type"], "unknown", "every family has # TYPE: {s}");
        if s["type"] == "counter" {
            assert!(s["name"].as_str().unwrap().ends_with("_total") || s["name"].as_str().unwrap().ends_with("_created"), "{s}");
        }
        if s["type"] == "histogram" {
            assert!(family.ends_with("_seconds"), "durations in seconds: {s}");
        }
    }
    assert_eq!(value(&before, "aros_robots_online", &[]), 1.0);
    assert_eq!(value(&before, "aros_links_open", &[("kind", "agent")]), 1.0);
    let samples_before = value(&before, "aros_ingest_samples_total", &[]);

    // A trial, an e-stop press and a release move their counters.
    let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).unwrap()["id"].clone();
    let t = start_when_ready(port, json!({"robot_id": robot["id"], "path_id": short, "controller": "pd"})).await;
    let done = wait_for(port, &format!("/api/v1/trials/{}", t["id"]), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let stored = done["telemetry_samples"].as_f64().unwrap();
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{}/estop", robot["id"]), None).await;
    assert_eq!(code, 200);
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{}/release", robot["id"]), None).await;
    assert_eq!(code, 200);
    let after = parse(&scrape(metrics_port).await);
    assert!(value(&after, "aros_ingest_samples_total", &[]) - samples_before >= stored, "every stored sample counted");
    assert!(value(&after, "aros_ingest_batches_total", &[]) > 0.0);
    assert!(value(&after, "aros_ingest_commit_seconds_count", &[]) > 0.0);
    assert!(value(&after, "aros_ingest_ack_latency_seconds_count", &[]) > 0.0);
    assert_eq!(value(&after, "aros_trials_ended_total", &[("status", "completed")]), 1.0);
    assert_eq!(value(&after, "aros_estops_total", &[("scope", "robot")]), 1.0);
    assert_eq!(value(&after, "aros_releases_total", &[("scope", "robot")]), 1.0);
    assert!(value(&after, "aros_http_requests_total", &[("route", "/api/v1/trials"), ("method", "POST"), ("status", "201")]) >= 1.0);
    assert!(
        value(&after, "aros_http_requests_total", &[("route", "/api/v1/trials/{id}"), ("method", "GET"), ("status", "200")]) >= 1.0,
        "routes by pattern, not by id"
    );
    assert!(value(&after, "aros_http_request_duration_seconds_count", &[("route", "/api/v1/trials")]) >= 1.0);
    for gauge in ["aros_ingest_queue_depth", "aros_simulation_queue_depth", "aros_estop_latches_pending"] {
        assert!(after.iter().any(|s| s["name"] == gauge), "{gauge} is exported");
    }
}
