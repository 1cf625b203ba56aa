//! The ROS 2 bridge end to end, against an independent robot base: a
//! separate Python process on Eclipse Cyclone DDS (`scripts/ros2_peer.py
//! base`, PyPI `cyclonedds` and `utm`), which subscribes `/cmd_vel`,
//! integrates a skid-steer with slip and noise, publishes `/odom` (50 Hz),
//! `/imu/data` (100 Hz) and `/fix` (5 Hz) or serves NMEA over TCP, and keeps
//! its own ground truth. `aros-server` and `aros-agent run --robot ros2` are
//! the real binaries; trials start through the REST API. Each test has its
//! own `ROS_DOMAIN_ID`, and everything is on loopback. Needs the base's
//! Python (`AROS_DDS_PYTHON`, set up by `scripts/test.sh`), so it is run by
//! the test script with `--ignored`. Every wait is bounded.

mod common;

use common::*;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::process::{ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A domain per test: the process id spreads parallel runs, the offset
/// separates this binary's six tests. Domains stay in 1–90: RTPS maps domain d
/// to UDP ports 7400 + 250·d + …, and above d = 101 those fall in Linux's
/// ephemeral range (32768–60999), where any socket on the machine may hold
/// the port a participant needs (ROS 2's "The ROS_DOMAIN_ID" concept page
/// says the same). 96–101 are `ros2_interop`'s.
fn domain(offset: u16) -> u16 {
    1 + (std::process::id() % 15) as u16 * 6 + offset
}

/// The base's output, as it comes.
#[derive(Clone, Default)]
struct BaseLog(Arc<Mutex<Vec<Value>>>);

impl BaseLog {
    fn lines(&self) -> Vec<Value> {
        self.0.lock().unwrap().clone()
    }
    /// The commands received after wall time `t` [UNIX s]: (wall, v, ω).
    fn commands_after(&self, t: f64) -> Vec<(f64, f64, f64)> {
        self.lines()
            .iter()
            .filter(|l| l["wall"].as_f64().is_some_and(|w| w >= t))
            .map(|l| (l["wall"].as_f64().unwrap(), l["cmd"][0].as_f64().unwrap(), l["cmd"][1].as_f64().unwrap()))
            .collect()
    }
    fn last_cmd(&self) -> Option<(f64, f64, f64)> {
        self.commands_after(0.0).last().copied()
    }
    /// The base's newest true pose (x, y, θ).
    fn last_truth(&self) -> Option<(f64, f64, f64)> {
        self.lines().iter().rev().find_map(|l| {
            let t = l["truth"].as_array().filter(|t| t.len() == 4)?;
            Some((t[1].as_f64()?, t[2].as_f64()?, t[3].as_f64()?))
        })
    }
    fn summary(&self) -> Option<Value> {
        self.lines().into_iter().find_map(|l| l.get("summary").cloned())
    }
}

struct Base {
    proc: Proc,
    stdin: ChildStdin,
    log: BaseLog,
}

impl Base {
    fn start(domain: u16, start: (f64, f64, f64), path: &std::path::Path, extra: &[&str]) -> Base {
        let python = std::env::var("AROS_DDS_PYTHON")
            .expect("AROS_DDS_PYTHON: a python with `cyclonedds` and `utm` (scripts/test.sh installs them into target/dds-venv)");
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/ros2_peer.py");
        let (x, y, th) = (start.0.to_string(), start.1.to_string(), start.2.to_string());
        let mut args = vec![script, "base", "--start", &x, &y, &th, "--path", path.to_str().unwrap()];
        let d = domain.to_string();
        args.extend(["--domain", &d]);
        args.extend(extra);
        let mut child =
            Command::new(python).args(&args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().expect("the base starts");
        let stdin = child.stdin.take().unwrap();
        let log = BaseLog::default();
        let (l, out) = (log.clone(), child.stdout.take().unwrap());
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    l.0.lock().unwrap().push(v);
                }
            }
        });
        let mut base = Base { proc: Proc(child), stdin, log };
        base.wait_until(Duration::from_secs(20), "ready", |l| l.lines().iter().any(|v| v.get("ready").is_some()));
        base
    }

    fn send(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
    }

    fn wait_until(&mut self, timeout: Duration, what: &str, pred: impl Fn(&BaseLog) -> bool) {
        let deadline = Instant::now() + timeout;
        while !pred(&self.log) {
            if let Ok(Some(status)) = self.proc.0.try_wait() {
                panic!("the base exited ({status}) while the test waited for: {what} (its stderr is above)");
            }
            assert!(Instant::now() < deadline, "timed out waiting for the base: {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM, then the summary it prints.
    fn finish(self) -> Value {
        let _ = Command::new("kill").args(["-TERM", &self.proc.0.id().to_string()]).status();
        let deadline = Instant::now() + Duration::from_secs(10);
        while self.log.summary().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.log.summary().expect("the base prints a summary on SIGTERM")
    }
}

fn unix_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64()
}

/// A server with the demo's orchard and paths (no demo robots), a robot
/// registered for the agent, the base at the path's start and the agent
/// driving it.
struct Rig {
    port: u16,
    robot: i64,
    token: String,
    domain: u16,
    agent_extra: Vec<String>,
    path_id: i64,
    /// The path's duration [s].
    duration: f64,
    base: Base,
    agent: Proc,
    _server: Proc,
    dir: common::Scratch,
}

impl Rig {
    /// `path_s`: 300 for the seeded 5-minute path, anything else generates one.
    async fn start(tag: &str, domain: u16, path_s: f64, base_extra: &[&str], agent_extra: &[&str]) -> Rig {
        Self::start_at(tag, domain, path_s, None, base_extra, agent_extra).await
    }

    /// [`Rig::start`] with the base parked at `at` (map frame) instead of the path's start.
    async fn start_at(tag: &str, domain: u16, path_s: f64, at: Option<(f64, f64, f64)>, base_extra: &[&str], agent_extra: &[&str]) -> Rig {
        let dir = temp_dir(tag);
        let port = free_port();
        let server = server_with(&dir.join("aros.db"), port, 1.0, &["--demo", "--demo-robots", "0"]);
        wait_for(port, "/api/v1/paths", Duration::from_secs(30), |v| v.as_array().is_some_and(|a| a.len() >= 2)).await;
        let (code, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": format!("base-{tag}")}))).await;
        assert_eq!(code, 201, "{r}");
        let (robot, token) = (r["id"].as_i64().unwrap(), r["token"].as_str().unwrap().to_string());
        let path_id = if path_s == 300.0 {
            let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
            paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).expect("the seeded 5-minute path")["id"].as_i64().unwrap()
        } else {
            let (code, p) = call(port, "POST", "/api/v1/paths", Some(json!({"orchard_id": 1, "name": tag, "spec": {"target_duration": path_s}}))).await;
            assert_eq!(code, 201, "{p}");
            p["id"].as_i64().unwrap()
        };
        let (_, p) = call(port, "GET", &format!("/api/v1/paths/{path_id}?full=true"), None).await;
        let duration = p["duration_s"].as_f64().unwrap();
        let points: Vec<[f64; 2]> = p["points"].as_array().unwrap().iter().map(|q| [q["x"].as_f64().unwrap(), q["y"].as_f64().unwrap()]).collect();
        let first = &p["points"][0];
        let start = (first["x"].as_f64().unwrap(), first["y"].as_f64().unwrap(), first["theta"].as_f64().unwrap());
        let polyline = dir.join("path.json");
        std::fs::write(&polyline, serde_json::to_string(&points).unwrap()).unwrap();
        let base = Base::start(domain, at.unwrap_or(start), &polyline, base_extra);
        let agent_extra: Vec<String> = agent_extra.iter().map(|s| s.to_string()).collect();
        let agent = spawn_agent(port, &token, domain, &dir, &agent_extra);
        wait_for(port, &format!("/api/v1/robots/{robot}"), Duration::from_secs(30), |v| v["link"] == "online").await;
        Rig { port, robot, token, domain, agent_extra, path_id, duration, base, agent, _server: server, dir }
    }

    /// The agent again, on the same spool (after it exited).
    fn restart_agent(&mut self) {
        self.agent = spawn_agent(self.port, &self.token, self.domain, &self.dir, &self.agent_extra);
    }

    /// A trial once the robot passes its readiness checks (the base stands
    /// at the path's start; its RTK fix has to hold 5 s first).
    async fn start_trial(&self, controller: &str) -> i64 {
        wait_ready(self.port, self.robot, self.path_id).await;
        self.post_trial(json!({"robot_id": self.robot, "path_id": self.path_id, "controller": controller})).await
    }

    /// A trial wherever the base is now (`"force": true`).
    async fn start_trial_forced(&self, controller: &str) -> i64 {
        self.post_trial(json!({"robot_id": self.robot, "path_id": self.path_id, "controller": controller, "force": true})).await
    }

    async fn post_trial(&self, body: Value) -> i64 {
        let (code, t) = call(self.port, "POST", "/api/v1/trials", Some(body)).await;
        assert_eq!(code, 201, "{t}");
        t["id"].as_i64().unwrap()
    }

    async fn wait_ended(&self, id: i64, timeout: Duration) -> Value {
        let r = wait_for(self.port, &format!("/api/v1/trials/{id}"), timeout, |v| v["status"] != "queued" && v["status"] != "running").await;
        eprintln!("trial {id}: {} {}", r["status"], r["error"]);
        r
    }

    fn agent_log(&self) -> String {
        std::fs::read_to_string(self.dir.join("agent.log")).unwrap_or_default()
    }
}

/// `aros-agent run --robot ros2` on `ROS_DOMAIN_ID` = `domain`, its stderr
/// appended to `dir/agent.log`.
fn spawn_agent(port: u16, token: &str, domain: u16, dir: &std::path::Path, extra: &[String]) -> Proc {
    let (server_url, spool) = (format!("http://127.0.0.1:{port}"), dir.join("spool"));
    let log = std::fs::OpenOptions::new().create(true).append(true).open(dir.join("agent.log"));
    Proc(
        Command::new(agent_binary())
            .args(["run", "--robot", "ros2", "--name", "field-base", "--server", &server_url, "--spool", spool.to_str().unwrap()])
            .args(extra)
            .env("AROS_ROBOT_TOKEN", token)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .stdout(Stdio::null())
            .stderr(log.map(Stdio::from).unwrap_or(Stdio::null()))
            .spawn()
            .unwrap(),
    )
}

/// The headline: a trial on the 5-minute path, started through the REST
/// API, runs onboard against the base and completes with metrics; the
/// base's own truth stays within 0.3 m of the path throughout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn a_trial_on_the_five_minute_path_drives_the_base_within_0_3_m() {
    let rig = Rig::start("bridged", domain(0), 300.0, &[], &[]).await;
    let id = rig.start_trial("nmpc").await;
    let done = rig.wait_ended(id, Duration::from_secs(420)).await;
    assert_eq!(done["status"], "completed", "{done}\nagent log:\n{}", rig.agent_log());
    let m = &done["metrics"];
    assert!(m["rmse"]["x"].as_f64().is_some_and(|v| v.is_finite()), "metrics from the EKF estimate: {m}");
    assert!(m["rmse_truth"].is_null() && m["cross_track_truth"].is_null(), "a robot trial has no ground truth: {m}");
    eprintln!("bridged trial: RMSE sum {}, cross-track (EKF) rms {} m", m["rmse"]["sum"], m["cross_track"]["rms_m"]);
    let csv = telemetry_csv(rig.port, id).await;
    let samples = csv.lines().count() - 1;
    assert!(samples > 300 * 25 - 50, "every 25 Hz sample is stored: {samples} lines");
    raw_record_in_mcap(rig.port, id, samples, &rig.dir).await;
    let Rig { base, .. } = rig;
    let s = base.finish();
    eprintln!("base: {s}");
    let max = s["max_xtrack"].as_f64().unwrap();
    assert!(max <= 0.3, "cross-track error against the base's truth: max {max} m (rms {})", s["rms_xtrack"]);
    assert!(s["commands"].as_u64().unwrap() >= 300 * 25 - 100, "25 Hz commands: {}", s["commands"]);
    assert!(s["estimates"].as_u64().unwrap() >= 300 * 14 - 100, "the EKF estimate on /aros/odometry at 14 Hz: {}", s["estimates"]);
    assert_eq!((s["last_estimate"][0].as_str(), s["last_estimate"][1].as_str()), (Some("map"), Some("base_link")));
}

/// The trial's MCAP export, read by PyPI's ROS 2 reader (every message
/// decoded by the file's own schemas): the raw record is there, each topic
/// at the rate the loop consumed it: wheel odometry and the IMU at the
/// EKF's 14 Hz (the base publishes 50 and 100 Hz; the loop takes the newest
/// at each tick), the fix at the base's 5 Hz, the battery at its 1 Hz,
/// `/cmd_vel` as published at 25 Hz; with the estimate's channels.
async fn raw_record_in_mcap(port: u16, id: i64, samples: usize, dir: &std::path::Path) {
    let Ok(python) = std::env::var("AROS_MCAP_PYTHON") else {
        eprintln!("AROS_MCAP_PYTHON unset: the MCAP check is skipped (scripts/test.sh runs it)");
        return;
    };
    let url = format!("http://127.0.0.1:{port}/api/v1/trials/{id}/telemetry?format=mcap");
    let resp = reqwest::Client::new().get(url).bearer_auth(TOKEN).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let file = dir.join(format!("trial-{id}.mcap"));
    std::fs::write(&file, resp.bytes().await.unwrap()).unwrap();
    let out = Command::new(python).arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/mcap_check.py")).arg(&file).output().unwrap();
    assert!(out.status.success(), "the PyPI reader refused the file: {}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    let topic = |t: &str| report["topics"][t].clone();
    let seconds = samples as f64 * 0.04;
    let rate = |t: &str| topic(t)["count"].as_f64().unwrap_or(0.0) / seconds;
    eprintln!(
        "raw record over {seconds:.0} s: /odom {:.2} Hz, /imu/data {:.2} Hz, /fix {:.2} Hz, /battery_state {:.2} Hz, /cmd_vel {:.2} Hz",
        rate("/odom"),
        rate("/imu/data"),
        rate("/fix"),
        rate("/battery_state"),
        rate("/cmd_vel")
    );
    for (t, hz, tol) in [("/odom", 14.0, 0.5), ("/imu/data", 14.0, 0.5), ("/fix", 5.0, 0.25), ("/battery_state", 1.0, 0.1), ("/cmd_vel", 25.0, 0.3)] {
        assert!((rate(t) - hz).abs() <= tol, "{t}: {:.2} Hz, expected {hz} Hz: {}", rate(t), topic(t));
    }
    for (t, ty) in [
        ("/odom", "nav_msgs/msg/Odometry"),
        ("/imu/data", "sensor_msgs/msg/Imu"),
        ("/fix", "sensor_msgs/msg/NavSatFix"),
        ("/battery_state", "sensor_msgs/msg/BatteryState"),
        ("/cmd_vel", "geometry_msgs/msg/Twist"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/aros/odometry", "nav_msgs/msg/Odometry"),
        ("/aros/tracking_error", "aros_msgs/msg/TrackingError"),
    ] {
        assert_eq!(topic(t)["schema"], ty, "{t}");
    }
    for t in ["/aros/odometry", "/tf", "/aros/reference", "/aros/tracking_error", "/aros/record"] {
        assert_eq!(topic(t)["count"].as_u64(), Some(samples as u64), "{t}: one per sample");
    }
    assert!(report["topics"].get("/aros/ground_truth").is_none(), "a robot has no ground truth");
    // The base's messages as they came: its frames and its covariances.
    let odom = &topic("/odom")["first"];
    assert_eq!((odom["header"]["frame_id"].as_str(), odom["child_frame_id"].as_str()), (Some("odom"), Some("base_link")), "{odom}");
    assert_eq!(odom["twist"]["covariance"][0].as_f64(), Some(1e-4), "{odom}");
    let fix = &topic("/fix")["first"];
    assert_eq!((fix["status"]["status"].as_i64(), fix["position_covariance_type"].as_u64()), (Some(2), Some(2)), "{fix}");
    assert!(fix["header"]["stamp"]["sec"].as_i64().unwrap() > 1_700_000_000, "the base's own stamp: {fix}");
    let tf = &topic("/tf")["first"]["transforms"];
    assert_eq!(tf[0]["child_frame_id"], "odom", "map → odom → base_link with wheel odometry: {tf}");
    assert_eq!(tf[1]["header"]["frame_id"], "odom", "{tf}");
}

/// E-stop through the REST API: the base receives a zero twist. The
/// latency from the request to the base (p50/p99 over the presses) is
/// printed, not asserted; `AROS_ESTOP_PRESSES` sets how many (3 by default).
/// This base is a Jazzy diff_drive_controller's: `TwistStamped` on
/// `/diff_drive_controller/cmd_vel`, reached by `--cmd-vel-stamped` and a remap.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn an_estop_through_rest_reaches_the_base_as_a_zero_twist() {
    let presses: usize = std::env::var("AROS_ESTOP_PRESSES").ok().and_then(|n| n.parse().ok()).unwrap_or(3);
    let topic = "/diff_drive_controller/cmd_vel";
    let remap = format!("/cmd_vel:={topic}");
    let mut rig = Rig::start("estop", domain(1), 300.0, &["--stamped", "--cmd-topic", topic], &["--cmd-vel-stamped", "-r", &remap]).await;
    let mut latencies = Vec::new();
    for press in 0..presses {
        // After the first e-stop the base stands where it stopped, off the start.
        let id = if press == 0 { rig.start_trial("pd").await } else { rig.start_trial_forced("pd").await };
        // Wait until the base is being driven.
        rig.base.wait_until(Duration::from_secs(20), "a moving command", |l| l.last_cmd().is_some_and(|c| c.1.abs() > 0.05));
        let pressed = unix_now();
        let (code, r) = call(rig.port, "POST", &format!("/api/v1/robots/{}/estop", rig.robot), None).await;
        assert!(code == 200 || code == 202, "{code} {r}");
        rig.base.wait_until(Duration::from_secs(5), "a zero twist after the e-stop", |l| l.commands_after(pressed).iter().any(|c| c.1 == 0.0 && c.2 == 0.0));
        let zero = rig.base.log.commands_after(pressed).into_iter().find(|c| c.1 == 0.0 && c.2 == 0.0).unwrap();
        latencies.push((zero.0 - pressed) * 1e3);
        let done = rig.wait_ended(id, Duration::from_secs(10)).await;
        assert_eq!(done["status"], "stopped", "{done}");
        // It stays stopped: every later command is zero.
        std::thread::sleep(Duration::from_millis(300));
        assert!(rig.base.log.commands_after(zero.0).iter().all(|c| c.1 == 0.0 && c.2 == 0.0), "only zero twists after the e-stop");
        let (code, r) = call(rig.port, "POST", &format!("/api/v1/robots/{}/release", rig.robot), None).await;
        assert!(code == 200 || code == 202, "{code} {r}");
        wait_for(rig.port, &format!("/api/v1/robots/{}", rig.robot), Duration::from_secs(5), |v| v["estop"] == false).await;
    }
    latencies.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| latencies[((latencies.len() - 1) as f64 * p).round() as usize];
    eprintln!("e-stop REST request → zero twist at the base over {presses} presses: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms", q(0.5), q(0.99), q(1.0));
}

/// The base stops publishing `/odom` mid-trial: the agent stops the trial
/// (failed, with the reason) and the base receives zero twists.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn a_silent_odom_is_a_safety_stop_with_zero_twists() {
    let mut rig = Rig::start("silent", domain(2), 300.0, &[], &[]).await;
    let id = rig.start_trial("nmpc").await;
    rig.base.wait_until(Duration::from_secs(20), "a moving command", |l| l.last_cmd().is_some_and(|c| c.1.abs() > 0.05));
    std::thread::sleep(Duration::from_secs(2));
    let silenced = unix_now();
    rig.base.send("silence odom");
    let done = rig.wait_ended(id, Duration::from_secs(10)).await;
    assert_eq!(done["status"], "failed", "{done}");
    let reason = done["error"].as_str().unwrap_or_default();
    assert!(reason.contains("odometry") && reason.contains("/odom"), "the reason names the silent sensor: {reason}");
    let after = rig.base.log.commands_after(silenced);
    let first_zero = after.iter().position(|c| c.1 == 0.0 && c.2 == 0.0).expect("a zero twist after the silence");
    let stop_latency = after[first_zero].0 - silenced;
    assert!(stop_latency < 1.0, "stopped {stop_latency:.3} s after /odom fell silent (timeout 0.5 s)");
    assert!(after[first_zero..].iter().all(|c| c.1 == 0.0 && c.2 == 0.0), "only zero twists after the safety stop");
    eprintln!("/odom silent → zero twist after {:.0} ms", stop_latency * 1e3);
}

/// GNSS straight from the receiver: the base serves NMEA GGA (with junk
/// and a checksum error now and then) on a loopback port instead of
/// publishing `/fix`, the agent reads it with `--gnss nmea+tcp://`, and the
/// trial completes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn gnss_over_nmea_tcp_replaces_fix_and_the_trial_completes() {
    let nmea = free_port().to_string();
    let gnss = format!("nmea+tcp://127.0.0.1:{nmea}");
    let rig = Rig::start("nmea", domain(3), 100.0, &["--nmea-port", &nmea], &["--gnss", &gnss]).await;
    let id = rig.start_trial("nmpc").await;
    let done = rig.wait_ended(id, Duration::from_secs_f64(rig.duration + 60.0)).await;
    assert_eq!(done["status"], "completed", "{done}\nagent log:\n{}", rig.agent_log());
    let csv = telemetry_csv(rig.port, id).await;
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let fix_col = header.iter().position(|h| *h == "fix").expect("a fix column");
    let fixes = csv.lines().skip(1).filter(|l| l.split(',').nth(fix_col) == Some("4")).count();
    assert!(fixes as f64 > 0.9 * (csv.lines().count() - 1) as f64, "RTK fixed from the NMEA stream in {fixes} of {} samples", csv.lines().count() - 1);
    let rig_duration = rig.duration;
    let Rig { base, .. } = rig;
    let s = base.finish();
    eprintln!("NMEA base: {s}");
    assert!(s["nmea"].as_u64().unwrap() as f64 > 4.5 * rig_duration, "the base served GGA: {s}");
    assert!(s["max_xtrack"].as_f64().unwrap() <= 0.3, "cross-track with NMEA GNSS: {s}");
}

/// SIGTERM mid-trial: the agent publishes zero twists for half a second
/// before it exits, and the trial ends `interrupted`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn sigterm_sends_zero_twists_for_half_a_second_and_interrupts_the_trial() {
    let mut rig = Rig::start("sigterm", domain(4), 300.0, &[], &[]).await;
    let id = rig.start_trial("pd").await;
    rig.base.wait_until(Duration::from_secs(20), "a moving command", |l| l.last_cmd().is_some_and(|c| c.1.abs() > 0.05));
    let sent = unix_now();
    let _ = Command::new("kill").args(["-TERM", &rig.agent.0.id().to_string()]).status();
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = rig.agent.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the agent exits after SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "a clean exit: {status}");
    std::thread::sleep(Duration::from_millis(200));
    let after = rig.base.log.commands_after(sent);
    let first_zero = after.iter().position(|c| c.1 == 0.0 && c.2 == 0.0).expect("zero twists after SIGTERM");
    let zeros = &after[first_zero..];
    assert!(zeros.iter().all(|c| c.1 == 0.0 && c.2 == 0.0), "nothing but zero after the first");
    let span = zeros.last().unwrap().0 - zeros[0].0;
    assert!(zeros.len() >= 10 && span >= 0.4, "{} zero twists over {span:.3} s", zeros.len());
    // The trial's end, spooled as the agent exited, reaches the server when the agent is back.
    rig.restart_agent();
    let done = rig.wait_ended(id, Duration::from_secs(30)).await;
    assert_eq!(done["status"], "interrupted", "{done}");
    assert!(done["error"].as_str().unwrap_or_default().contains("shut down"), "{done}");
    eprintln!("SIGTERM → {} zero twists over {:.0} ms", zeros.len(), span * 1e3);
}

/// The field day's start on the DDS base: parked 3 m down the lane and
/// turned 90°, the agent localizes it while idle, the trial is refused
/// naming its pose, go-to-start drives the base (by its own truth) within
/// the tolerances, and the trial then passes readiness and starts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the Cyclone DDS base: run by scripts/test.sh"]
async fn a_base_parked_off_the_start_is_driven_there_and_then_starts_its_trial() {
    let rig = Rig::start_at("approach", domain(5), 300.0, Some((3.0, 0.0, std::f64::consts::FRAC_PI_2)), &[], &[]).await;
    let ready = format!("/api/v1/robots/{}/readiness?path_id={}", rig.robot, rig.path_id);
    let r = wait_for(rig.port, &ready, Duration::from_secs(30), |v| {
        v["checks"].as_array().is_some_and(|c| c.iter().any(|c| c["check"] == "rtk_fix" && c["pass"] == true))
    })
    .await;
    assert_eq!(r["ready"], false, "{r}");
    let (code, e) = call(rig.port, "POST", "/api/v1/trials", Some(json!({"robot_id": rig.robot, "path_id": rig.path_id, "controller": "nmpc"}))).await;
    assert_eq!((code, e["error"].as_str()), (409, Some("not_ready")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("from the path's start (limit 0.5 m)"), "{e}");
    let (code, a) = call(rig.port, "POST", &format!("/api/v1/robots/{}/go-to-start", rig.robot), Some(json!({"path_id": rig.path_id}))).await;
    assert_eq!((code, a["kind"].as_str()), (201, Some("approach")), "{a}");
    let done = rig.wait_ended(a["id"].as_i64().unwrap(), Duration::from_secs(150)).await;
    assert_eq!(done["status"], "completed", "{done}");
    let (x, y, th) = rig.base.log.last_truth().expect("the base's truth");
    let (_, p) = call(rig.port, "GET", &format!("/api/v1/paths/{}", rig.path_id), None).await;
    let (sx, sy, sth) = (p["points"][0]["x"].as_f64().unwrap(), p["points"][0]["y"].as_f64().unwrap(), p["points"][0]["theta"].as_f64().unwrap());
    let (d, dh) = ((x - sx).hypot(y - sy), aros_agent::geometry::wrap_angle(th - sth).abs().to_degrees());
    eprintln!("DDS base approach from (3, 0, 90°): {} s, the base's truth {d:.3} m and {dh:.1}° from the start", done["metrics"]["duration_s"]);
    assert!(d <= 0.5 && dh <= 15.0, "the base ended at ({x:.3}, {y:.3}, {th:.3})");
    wait_ready(rig.port, rig.robot, rig.path_id).await;
    let id = rig.start_trial("nmpc").await;
    let (code, _) = call(rig.port, "POST", &format!("/api/v1/trials/{id}/stop"), None).await;
    assert_eq!(code, 200);
}
