//! The ROS 2 side against an independent peer: Eclipse Cyclone DDS from
//! PyPI (`scripts/ros2_peer.py`), on loopback, on its own `ROS_DOMAIN_ID`.
//! The agent publishes its estimate on `/aros/odometry`; the peer must
//! decode every field (header, frames, pose, quaternion, covariances,
//! twist) as ROS 2 defines them. Needs the peer's Python (`AROS_DDS_PYTHON`,
//! which `scripts/test.sh` sets up), so it is run by the test script with
//! `--ignored`.

use aros_agent::geometry::{Pose, Twist};
use aros_agent::ros2::{OdometryPublisher, Ros2Node};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
#[ignore = "needs the Cyclone DDS peer: run by scripts/test.sh"]
fn a_cyclone_dds_peer_decodes_the_agents_odometry() {
    let python = std::env::var("AROS_DDS_PYTHON").expect("AROS_DDS_PYTHON: a python with `cyclonedds` (scripts/test.sh installs it into target/dds-venv)");
    // 96–101: below RTPS's ports in Linux's ephemeral range (domain ≤ 101),
    // and apart from `ros2_bridge`'s 1–95.
    let domain = 96 + (std::process::id() % 6) as u16;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/ros2_peer.py");
    let mut peer = Command::new(python)
        .args([script, "echo-odometry", &domain.to_string(), "/aros/odometry", "5", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the peer starts");
    let mut lines = BufReader::new(peer.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().and_then(|l| l.ok()).as_deref(), Some("ready"));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let mut node = Ros2Node::new(domain, "aros_agent_test").unwrap();
    let odom = OdometryPublisher::new(&mut node, "/aros/odometry").unwrap();
    let pose = Pose { x: 12.5, y: -2.75, theta: 2.5 };
    let twist = Twist { v: 0.85, omega: -0.3 };
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got = Vec::new();
    while got.len() < 5 && Instant::now() < deadline {
        odom.publish(1_765_000_000.25, &pose, &twist, 0.0004, 0.0025).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        got.extend(rx.try_iter());
    }
    let _ = peer.kill();
    let _ = peer.wait();
    assert!(got.len() >= 5, "the peer received {} messages in 20 s", got.len());
    let m: serde_json::Value = serde_json::from_str(&got[0]).unwrap();
    assert_eq!(m["header"]["frame_id"], "map");
    assert_eq!(m["child_frame_id"], "base_link");
    assert_eq!((m["header"]["stamp"]["sec"].as_i64(), m["header"]["stamp"]["nanosec"].as_u64()), (Some(1_765_000_000), Some(250_000_000)));
    let p = &m["pose"]["pose"];
    assert_eq!((p["position"]["x"].as_f64(), p["position"]["y"].as_f64(), p["position"]["z"].as_f64()), (Some(12.5), Some(-2.75), Some(0.0)));
    let q = &p["orientation"];
    let yaw = (2.0 * q["w"].as_f64().unwrap() * q["z"].as_f64().unwrap()).atan2(1.0 - 2.0 * q["z"].as_f64().unwrap().powi(2));
    assert!((yaw - 2.5).abs() < 1e-12, "yaw {yaw}");
    let c = m["pose"]["covariance"].as_array().unwrap();
    assert_eq!((c.len(), c[0].as_f64(), c[7].as_f64(), c[35].as_f64()), (36, Some(0.0004), Some(0.0004), Some(0.0025)));
    let t = &m["twist"]["twist"];
    assert_eq!((t["linear"]["x"].as_f64(), t["angular"]["z"].as_f64()), (Some(0.85), Some(-0.3)));
}
