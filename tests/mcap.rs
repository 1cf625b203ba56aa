//! The MCAP export in the ROS 2 profile, read back two ways: by the `mcap`
//! crate with our CDR decoding checked against the stored telemetry, and
//! (with `AROS_MCAP_PYTHON`, which scripts/test.sh sets) by PyPI's `mcap`
//! and `mcap-ros2-support`, which decode every message by the schema in the
//! file, with the Foxglove channels validated against Foxglove's published
//! schemas (`@foxglove/schemas`, installed with the dashboard's packages).

mod common;

use aros_agent::ros2_msgs::{from_cdr, Odometry, PoseStamped, TfMessage, TrackingError, Twist};
use common::*;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::time::Duration;

/// A finished simulation on the demo's short path: its MCAP file, its
/// stored telemetry as flat records (CSV rows by column name), the trial
/// (with its metrics) and its path (`?full=true`).
struct Exported {
    dir: Scratch,
    bytes: Vec<u8>,
    rows: Vec<BTreeMap<String, String>>,
    trial: Value,
    path: Value,
}

async fn exported() -> Exported {
    let dir = temp_dir("mcap");
    let port = free_port();
    let server = server(&dir.join("aros.db"), port, 1, 50.0);
    wait_for(port, "/api/v1/robots", Duration::from_secs(30), |v| v[0]["link"] == "online").await;
    let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).unwrap()["id"].clone();
    let (code, sim) = call(port, "POST", "/api/v1/simulations", Some(json!({"path_id": short, "controllers": ["nmpc"], "seed": 2}))).await;
    assert_eq!(code, 202, "{sim}");
    let id = sim["trial_ids"][0].as_i64().unwrap();
    wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(180), |v| v["status"] == "completed").await;
    let url = format!("http://127.0.0.1:{port}/api/v1/trials/{id}/telemetry?format=mcap");
    let resp = reqwest::Client::new().get(url).bearer_auth(TOKEN).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert_eq!(resp.headers()["content-type"], "application/x-mcap");
    let bytes = resp.bytes().await.unwrap().to_vec();
    let csv = telemetry_csv(port, id).await;
    let mut lines = csv.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines.map(|l| names.iter().cloned().zip(l.split(',').map(str::to_string)).collect()).collect();
    let (_, trial) = call(port, "GET", &format!("/api/v1/trials/{id}"), None).await;
    let (_, path) = call(port, "GET", &format!("/api/v1/paths/{}?full=true", trial["path_id"]), None).await;
    drop(server);
    Exported { dir, bytes, rows, trial, path }
}

/// `aros-agent metrics ARGS --json`: its JSON document, or its exit code and stderr.
fn metrics_cli(args: &[&std::ffi::OsStr]) -> Result<Value, (i32, String)> {
    let out = std::process::Command::new(agent_binary()).arg("metrics").args(args).arg("--json").output().unwrap();
    match out.status.success() {
        true => Ok(serde_json::from_slice(&out.stdout).unwrap()),
        false => Err((out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())),
    }
}

/// Every number of `want` equals `got`'s within 1e-9 (relative above 1).
fn same_numbers(got: &Value, want: &Value, at: &str) {
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => {
            for (k, v) in w {
                same_numbers(g.get(k).unwrap_or(&Value::Null), v, &format!("{at}.{k}"));
            }
        }
        (Value::Array(g), Value::Array(w)) => {
            assert_eq!(g.len(), w.len(), "{at}");
            for (i, (a, b)) in g.iter().zip(w).enumerate() {
                same_numbers(a, b, &format!("{at}[{i}]"));
            }
        }
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{at}: {a} from the bag, {b} stored");
        }
        (g, w) => assert_eq!(g, w, "{at}"),
    }
}

fn num(row: &BTreeMap<String, String>, col: &str) -> f64 {
    row[col].parse().unwrap_or_else(|_| panic!("{col}: {}", row[col]))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_export_is_ros2_cdr_that_decodes_to_the_stored_telemetry_and_its_metrics() {
    let Exported { dir, bytes, rows, trial, path } = exported().await;
    let n = rows.len();
    assert!(n > 500, "{n} samples");
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert!(!summary.chunk_indexes.is_empty() && summary.chunk_indexes.iter().all(|c| c.compression == "zstd"), "zstd chunks");
    assert!(summary.chunk_indexes.iter().all(|c| !c.message_index_offsets.is_empty()), "message indexes");
    let mut topics = BTreeMap::<String, Vec<mcap::Message>>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        topics.entry(m.channel.topic.clone()).or_default().push(m);
    }
    let per_sample = ["/aros/odometry", "/tf", "/cmd_vel", "/aros/reference", "/aros/tracking_error", "/aros/ground_truth", "/aros/location", "/aros/record"];
    for t in per_sample {
        assert_eq!(topics.get(t).map(Vec::len), Some(n), "{t}: one message per sample");
    }
    assert_eq!(topics["/aros/scene"].len(), 1);
    assert!(topics["/aros/log"].len() >= 2, "start and end at least");
    for (t, ms) in &topics {
        let ch = &ms[0].channel;
        let schema = ch.schema.as_ref().unwrap();
        if t.starts_with("/aros/location") || t.starts_with("/aros/scene") || t.starts_with("/aros/log") || t == "/aros/record" {
            assert_eq!((ch.message_encoding.as_str(), schema.encoding.as_str()), ("json", "jsonschema"), "{t}");
        } else {
            assert_eq!((ch.message_encoding.as_str(), schema.encoding.as_str()), ("cdr", "ros2msg"), "{t}");
        }
    }
    assert_eq!(topics["/cmd_vel"][0].channel.schema.as_ref().unwrap().name, "geometry_msgs/msg/Twist");
    // Decoded, each channel is the stored telemetry, sample by sample.
    for (i, row) in rows.iter().enumerate() {
        let close = |a: f64, b: f64, what: &str| assert!((a - b).abs() <= 1e-4, "sample {i} {what}: {a} vs {b}");
        let odom: Odometry = from_cdr(&topics["/aros/odometry"][i].data).unwrap();
        close(odom.pose.pose.position.x, num(row, "x_est"), "x_est");
        close(odom.pose.pose.position.y, num(row, "y_est"), "y_est");
        close(odom.pose.pose.orientation.yaw(), aros_agent::geometry::wrap_angle(num(row, "theta_est")), "theta_est");
        assert_eq!((odom.header.frame_id.as_str(), odom.child_frame_id.as_str()), ("map", "base_link"));
        let tf: TfMessage = from_cdr(&topics["/tf"][i].data).unwrap();
        close(tf.transforms[0].transform.translation.x, num(row, "x_est"), "tf x");
        let cmd: Twist = from_cdr(&topics["/cmd_vel"][i].data).unwrap();
        close(cmd.linear.x, num(row, "v_cmd"), "v_cmd");
        close(cmd.angular.z, num(row, "omega_cmd"), "omega_cmd");
        let r: PoseStamped = from_cdr(&topics["/aros/reference"][i].data).unwrap();
        close(r.pose.position.x, num(row, "x_ref"), "x_ref");
        let e: TrackingError = from_cdr(&topics["/aros/tracking_error"][i].data).unwrap();
        close(e.v_ref, num(row, "v_ref"), "v_ref");
        assert_eq!(e.segment, row["segment"], "sample {i}");
        let truth: Odometry = from_cdr(&topics["/aros/ground_truth"][i].data).unwrap();
        close(truth.pose.pose.position.x, num(row, "x"), "x (truth)");
        let stamp = odom.header.stamp.as_secs();
        assert!((topics["/aros/odometry"][i].log_time as f64 * 1e-9 - stamp).abs() < 1e-6, "header stamp = log time");
    }
    let meta = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(!meta.metadata_indexes.is_empty());

    // The record round-trips through `aros-agent metrics` to the trial's own metrics.
    let file = dir.join("trial.mcap");
    std::fs::write(&file, &bytes).unwrap();
    let path_file = dir.join("path.json");
    std::fs::write(&path_file, path.to_string()).unwrap();
    let doc = metrics_cli(&[file.as_os_str(), "--path".as_ref(), path_file.as_os_str()]).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(doc["samples"].as_u64(), Some(n as u64));
    let stored = &trial["metrics"];
    let ours = &doc["controllers"]["bag"];
    for key in [
        "rmse",
        "rmse_truth",
        "iac",
        "tturn",
        "tturn_truth",
        "by_segment",
        "localization",
        "cross_track",
        "cross_track_truth",
        "max_errors",
        "solver",
        "duration_s",
    ] {
        same_numbers(&ours[key], &stored[key], key);
    }
    // Clear errors: a topic the bag lacks, a topic of the wrong type, a broken file.
    let (code, e) = metrics_cli(&[file.as_os_str(), "--path".as_ref(), path_file.as_os_str(), "--pose-topic".as_ref(), "/odom".as_ref()]).unwrap_err();
    assert_eq!(code, 2);
    assert!(e.contains("no topic `/odom`") && e.contains("/aros/odometry (nav_msgs/msg/Odometry)"), "{e}");
    let (_, e) = metrics_cli(&[file.as_os_str(), "--path".as_ref(), path_file.as_os_str(), "--cmd-topic".as_ref(), "/aros/reference".as_ref()]).unwrap_err();
    assert!(e.contains("`/aros/reference` is `geometry_msgs/msg/PoseStamped`"), "{e}");
    let broken = dir.join("broken.mcap");
    std::fs::write(&broken, &bytes[..bytes.len() / 2]).unwrap();
    let (code, e) = metrics_cli(&[broken.as_os_str(), "--path".as_ref(), path_file.as_os_str()]).unwrap_err();
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("broken.mcap: not a readable MCAP file"), "{e}");
    assert!(!e.contains("panicked"), "{e}");

    // The independent reader.
    let Ok(python) = std::env::var("AROS_MCAP_PYTHON") else {
        eprintln!("AROS_MCAP_PYTHON unset: the PyPI reader's check is skipped (scripts/test.sh runs it)");
        return;
    };
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");
    let fox = dir.join("foxglove");
    std::fs::create_dir_all(&fox).unwrap();
    let dump = std::process::Command::new("node")
        .current_dir(web)
        .args(["-e", "const s=require('@foxglove/schemas/jsonschema'); const fs=require('fs'); for (const k of ['LocationFix','Log','SceneUpdate']) fs.writeFileSync(process.argv[1]+'/'+k+'.json', JSON.stringify(s[k]))"])
        .arg(&fox)
        .status()
        .unwrap();
    assert!(dump.success(), "@foxglove/schemas is installed with the dashboard's packages (npm ci in web/)");
    let out = std::process::Command::new(python).arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/mcap_check.py")).arg(&file).arg(&fox).output().unwrap();
    assert!(out.status.success(), "the PyPI reader refused the file: {}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["profile"], "ros2");
    assert_eq!(report["compression"], json!(["zstd"]));
    for t in per_sample {
        assert_eq!(report["topics"][t]["count"].as_u64(), Some(n as u64), "{t}: {}", report["topics"][t]);
    }
    let odom = &report["topics"]["/aros/odometry"]["first"];
    assert!((odom["pose"]["pose"]["position"]["x"].as_f64().unwrap() - num(&rows[0], "x_est")).abs() < 1e-4, "{odom}");
    assert_eq!(odom["child_frame_id"], "base_link");
    let err = &report["topics"]["/aros/tracking_error"]["first"];
    assert_eq!(err["segment"], rows[0]["segment"].as_str(), "{err}");
    // 25 Hz: n samples over (n − 1) × 40 ms.
    let t = &report["topics"]["/cmd_vel"];
    let span = (t["last_ns"].as_u64().unwrap() - t["first_ns"].as_u64().unwrap()) as f64 * 1e-9;
    assert!((span / (n - 1) as f64 - 0.04).abs() < 1e-6, "{span} s over {n} samples");
    assert_eq!(report["metadata"]["aros.trial"]["controller"], "nmpc");
    assert!(report["metadata"]["aros.orchard"]["origin_lat"].is_string());
    assert!(report["metadata"]["aros.software"]["aros"].is_string());
}

/// A bag written by mcap-ros2-support's writer (a third-party robot's
/// `/pose` and `/cmd_vel`), against a straight path: the metrics a hand
/// computation gives. Along x at 0.5 m/s with the pose 0.1 m to the left,
/// turned 0.05 rad, commanding 0.6 m/s: RMSE x 0, y 0.1, θ 0.05, v 0.1,
/// ω 0; IAC v = 0.6 m/s × 0.04 s × 251 samples, ω 0. (The path runs one
/// sample past the bag: at its last time a path's reference stands still.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_third_party_bag_gets_the_metrics_a_hand_computation_gives() {
    let Ok(python) = std::env::var("AROS_MCAP_PYTHON") else {
        eprintln!("AROS_MCAP_PYTHON unset: skipped (scripts/test.sh runs it)");
        return;
    };
    let dir = temp_dir("bag");
    let bag = dir.join("third.mcap");
    let st = std::process::Command::new(python).arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/mcap_check.py")).arg("write-bag").arg(&bag).status().unwrap();
    assert!(st.success());
    let samples: Vec<Value> = (0..=251).map(|k| json!({"t": k as f64 * 0.04, "x": 0.02 * k as f64, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0})).collect();
    let path = dir.join("line.json");
    std::fs::write(&path, json!({ "samples": samples }).to_string()).unwrap();
    let doc =
        metrics_cli(&[bag.as_os_str(), "--path".as_ref(), path.as_os_str(), "--pose-topic".as_ref(), "/pose".as_ref()]).unwrap_or_else(|e| panic!("{e:?}"));
    let m = &doc["controllers"]["bag"];
    let close = |got: &Value, want: f64| assert!((got.as_f64().unwrap() - want).abs() < 1e-9, "{got} vs {want}: {m}");
    close(&m["rmse"]["x"], 0.0);
    close(&m["rmse"]["y"], 0.1);
    close(&m["rmse"]["theta"], 0.05);
    close(&m["rmse"]["v"], 0.1);
    close(&m["rmse"]["omega"], 0.0);
    close(&m["rmse"]["sum"], 0.25);
    close(&m["iac"]["v"], 0.6 * 0.04 * 251.0);
    close(&m["iac"]["omega"], 0.0);
    close(&m["cross_track"]["rms_m"], 0.1);
    assert_eq!(doc["samples"].as_u64(), Some(251));
    assert!(m["rmse_truth"].is_null(), "no truth in a third party's bag");
    // A rosbag2 directory of it reads the same; SQLite storage is refused by name.
    let rosbag = dir.join("rosbag");
    std::fs::create_dir_all(&rosbag).unwrap();
    std::fs::copy(&bag, rosbag.join("rosbag_0.mcap")).unwrap();
    std::fs::write(
        rosbag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - rosbag_0.mcap\n",
    )
    .unwrap();
    let again = metrics_cli(&[rosbag.as_os_str(), "--path".as_ref(), path.as_os_str(), "--pose-topic".as_ref(), "/pose".as_ref()]).unwrap();
    assert_eq!(again["controllers"]["bag"]["rmse"], m["rmse"]);
    std::fs::write(rosbag.join("metadata.yaml"), "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n").unwrap();
    let (_, e) = metrics_cli(&[rosbag.as_os_str(), "--path".as_ref(), path.as_os_str()]).unwrap_err();
    assert!(e.contains("storage `sqlite3`") && e.contains("ros2 bag convert"), "{e}");
}

/// A trial on a simulated robot's onboard agent (the demo fleet's) keeps
/// the raw record: its wheel odometry and IMU at the EKF's 14 Hz, the GGA
/// sentence at the receiver's 5 Hz with the fix decoded from it (and its
/// track for Foxglove's map), and `/cmd_vel` as published at 25 Hz. The
/// odometry is the loop's own input: its twist is what the wheels gave.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_robots_trial_exports_its_raw_sensors() {
    let dir = temp_dir("mcap-raw");
    let port = free_port();
    let server = server(&dir.join("aros.db"), port, 1, 50.0);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(30), |v| v[0]["link"] == "online").await;
    let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).unwrap()["id"].clone();
    let t = start_when_ready(port, json!({"robot_id": robots[0]["id"], "path_id": short, "controller": "pd", "seed": 4})).await;
    let id = t["id"].as_i64().unwrap();
    let done = wait_for(port, &format!("/api/v1/trials/{id}"), Duration::from_secs(300), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let url = format!("http://127.0.0.1:{port}/api/v1/trials/{id}/telemetry?format=mcap");
    let resp = reqwest::Client::new().get(url).bearer_auth(TOKEN).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert_eq!(resp.headers()["content-length"].to_str().unwrap().parse::<usize>().ok(), resp.content_length().map(|n| n as usize));
    let bytes = resp.bytes().await.unwrap().to_vec();
    let (_, path) = call(port, "GET", &format!("/api/v1/paths/{}?full=true", done["path_id"]), None).await;
    drop(server);
    let mut topics = BTreeMap::<String, Vec<mcap::Message>>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        topics.entry(m.channel.topic.clone()).or_default().push(m);
    }
    let n = topics["/aros/record"].len();
    assert!(n > 500, "{n} samples");
    let seconds = n as f64 * 0.04;
    let rate = |t: &str| topics.get(t).map_or(0, Vec::len) as f64 / seconds;
    eprintln!(
        "simulated raw record over {seconds:.0} s: /odom {:.2} Hz, /imu/data {:.2} Hz, /nmea_sentence {:.2} Hz, /fix {:.2} Hz, /cmd_vel {:.2} Hz",
        rate("/odom"),
        rate("/imu/data"),
        rate("/nmea_sentence"),
        rate("/fix"),
        rate("/cmd_vel")
    );
    for (t, hz, tol) in [("/odom", 14.0, 0.3), ("/imu/data", 14.0, 0.3), ("/nmea_sentence", 5.0, 0.1), ("/fix", 5.0, 0.1), ("/aros/gnss", 5.0, 0.1)] {
        assert!((rate(t) - hz).abs() <= tol, "{t}: {:.2} Hz, expected {hz}", rate(t));
    }
    assert_eq!(topics["/cmd_vel"].len(), n, "one command published per 25 Hz tick");
    let odom: Odometry = from_cdr(&topics["/odom"][5].data).unwrap();
    assert_eq!((odom.header.frame_id.as_str(), odom.child_frame_id.as_str()), ("odom", "base_link"));
    let fix: aros_agent::ros2_msgs::NavSatFix = from_cdr(&topics["/fix"][3].data).unwrap();
    assert!((fix.latitude - 42.8).abs() < 0.5 && (fix.longitude + 80.3).abs() < 0.5, "near the orchard: {fix:?}");
    let gga: aros_agent::ros2_msgs::Sentence = from_cdr(&topics["/nmea_sentence"][3].data).unwrap();
    assert!(gga.sentence.starts_with("$GPGGA") || gga.sentence.starts_with("$GNGGA"), "{}", gga.sentence);
    let tf: TfMessage = from_cdr(&topics["/tf"][n / 2].data).unwrap();
    assert_eq!(
        tf.transforms.iter().map(|t| (t.header.frame_id.as_str(), t.child_frame_id.as_str())).collect::<Vec<_>>(),
        [("map", "odom"), ("odom", "base_link")]
    );
    // The chain ends where the estimate is: map → odom ∘ odom → base_link = map → base_link.
    let odometry: Odometry = from_cdr(&topics["/aros/odometry"][n / 2].data).unwrap();
    let (a, b) = (&tf.transforms[0].transform, &tf.transforms[1].transform);
    let th = a.rotation.yaw();
    let x = a.translation.x + th.cos() * b.translation.x - th.sin() * b.translation.y;
    let y = a.translation.y + th.sin() * b.translation.x + th.cos() * b.translation.y;
    assert!((x - odometry.pose.pose.position.x).abs() < 1e-9 && (y - odometry.pose.pose.position.y).abs() < 1e-9, "{x} {y} vs {odometry:?}");

    // Re-estimation from the file: the recorded settings give back the
    // recorded localization (the EKF starts from the first sample's estimate,
    // not the robot's estimate before the trial); RTK fixes distrusted
    // (σ 1 m against the default 7 mm) give a worse one, against the truth.
    let file = dir.join("raw.mcap");
    std::fs::write(&file, &bytes).unwrap();
    let path_file = dir.join("path.json");
    std::fs::write(&path_file, serde_json::to_vec(&path).unwrap()).unwrap();
    let reestimate = |extra: &[&str]| {
        let out =
            std::process::Command::new(agent_binary()).arg("reestimate").arg(&file).arg("--path").arg(&path_file).args(extra).arg("--json").output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<Value>(&out.stdout).unwrap()
    };
    let loc = |doc: &Value, row: &str| doc["controllers"][row]["localization"]["position_rms_m"].as_f64().unwrap();
    let same = reestimate(&[]);
    let (recorded, again) = (loc(&same, "recorded"), loc(&same, "reestimated"));
    eprintln!("localization rms against truth: {recorded:.4} m recorded, {again:.4} m re-estimated");
    assert!((again - recorded).abs() <= 0.01 * recorded, "{recorded} m recorded, {again} m re-estimated");
    let loose = reestimate(&["--ekf", r#"{"gnss_sigma_fixed": 1.0}"#]);
    eprintln!("with RTK σ 1 m: {:.4} m", loc(&loose, "reestimated"));
    assert!(loc(&loose, "reestimated") > 1.5 * recorded, "{} m with σ 1 m, {recorded} m recorded", loc(&loose, "reestimated"));
    assert_eq!(loose["ekf"]["gnss_sigma_fixed"].as_f64(), Some(1.0));
    let bad = std::process::Command::new(agent_binary())
        .arg("reestimate")
        .arg(&file)
        .arg("--path")
        .arg(&path_file)
        .args(["--ekf", r#"{"gnss_sigma": 1}"#])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown field `gnss_sigma`"), "{}", String::from_utf8_lossy(&bad.stderr));

    // Every topic the shipped Foxglove layout shows is in the file, and every
    // plotted field is one of its message's.
    let layout: Value = serde_json::from_str(include_str!("../docs/foxglove-layout.json")).unwrap();
    let mut shown = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        shown.extend(panel["topics"].as_object().into_iter().flat_map(|t| t.keys().cloned()));
        shown.extend(panel["topicColors"].as_object().into_iter().flat_map(|t| t.keys().cloned()));
        shown.extend(["followTopic", "topicToRender"].iter().filter_map(|k| panel[*k].as_str().map(str::to_string)));
        for p in panel["paths"].as_array().into_iter().flatten() {
            let (topic, field) = p["value"].as_str().unwrap().split_once('.').unwrap();
            shown.push(topic.to_string());
            let first = &topics[topic][0];
            let fields = first.channel.schema.as_ref().map(|s| String::from_utf8_lossy(&s.data).into_owned()).unwrap_or_default();
            let leaf = field.rsplit('.').next().unwrap();
            assert!(fields.lines().any(|l| l.split_whitespace().nth(1) == Some(leaf)), "{topic}.{field}: no field `{leaf}` in its schema");
        }
    }
    for t in &shown {
        assert!(topics.contains_key(t), "the layout shows `{t}`, which the file does not have");
    }
    assert!(shown.len() >= 8, "{shown:?}");

    if let Ok(python) = std::env::var("AROS_MCAP_PYTHON") {
        let out = std::process::Command::new(python).arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/mcap_check.py")).arg(&file).output().unwrap();
        assert!(out.status.success(), "the PyPI reader refused the file: {}", String::from_utf8_lossy(&out.stderr));
        let report: Value = serde_json::from_slice(&out.stdout).unwrap();
        for t in ["/odom", "/imu/data", "/fix", "/nmea_sentence", "/cmd_vel", "/aros/gnss"] {
            assert_eq!(report["topics"][t]["count"].as_u64(), Some(topics[t].len() as u64), "{t}");
        }
    }
}
