//! The server's log: structured events on standard error, one JSON object
//! per line with `--log-format json`, carrying the ids an operator looks
//! for (a robot's link, a trial's state, an e-stop).

#[path = "../../tests/common/mod.rs"]
mod common;

use common::*;
use serde_json::Value;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_logs_name_the_robot_of_every_link_change_and_e_stop() {
    let dir = temp_dir("logging");
    let port = free_port();
    let db = dir.join("aros.db");
    let _s = server_with(&db, port, 25.0, &["--demo", "--demo-robots", "1", "--log-format", "json"]);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(30), |v| v.as_array().is_some_and(|a| a.len() == 1 && a[0]["link"] == "online")).await;
    let robot = robots[0]["id"].as_i64().unwrap();
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!(code, 200);
    let (code, _) = call(port, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 200);
    let log = db.with_extension("log");
    let events = || -> Vec<Value> {
        std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap_or_else(|e| panic!("a log line that is not JSON ({e}): {l}")))
            .collect()
    };
    let find = |events: &[Value], message: &str| events.iter().find(|e| e["message"] == message && e["robot_id"] == robot).cloned();
    let mut seen = Vec::new();
    for _ in 0..50 {
        seen = events();
        if find(&seen, "e-stop released").is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let latched = find(&seen, "e-stop latched").unwrap_or_else(|| panic!("no e-stop event for robot {robot} in {seen:?}"));
    assert_eq!(latched["level"], "WARN");
    assert!(latched["timestamp"].is_string());
    assert!(find(&seen, "e-stop released").is_some());
    let link = find(&seen, "robot link").expect("the robot's link coming up is logged");
    assert_eq!(link["link"], "Online");
    assert!(seen.iter().any(|e| e["message"] == "listening" && e["addr"].as_str().is_some_and(|a| a.ends_with(&port.to_string()))));
}
