//! End to end against a real aros-server on loopback with a temporary
//! SQLite file: auth, orchards, paths, simulations stored as trials with the
//! agent's own metrics, telemetry export, comparisons, and clear errors.

use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::orchard::{Orchard, Path, PathSpec};
use aros_agent::trial::{run_trial_on, TrialConfig};
use aros_server::{build_app, Config};
use serde_json::{json, Value};
use std::time::Duration;

struct Server {
    base: String,
    token: String,
    _dir: TempDir,
}

struct TempDir(std::path::PathBuf);
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

async fn start() -> Server {
    let dir = std::env::temp_dir().join(format!("aros-e2e-{}-{}", std::process::id(), rand_suffix()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = Config {
        // The SQLite file, or a PostgreSQL database when AROS_TEST_POSTGRES is set.
        db: aros_server::store::db::scratch_database(&dir.join("aros.db")).await.unwrap(),
        listen: "127.0.0.1:0".into(),
        admin_token: None,
        admin_password: None,
        demo: false,
        demo_robots: 0,
        time_scale: 1.0,
        max_connections: 512,
        web_dir: Some(dir.join("no-dashboard")),
        log_format: Default::default(),
        tls_cert: None,
        tls_key: None,
        metrics_listen: None,
    };
    let (app, created, state) = build_app(&config).await.unwrap();
    let token = created.admin_token;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        aros_server::http::listener::serve(listener, app, Default::default(), Some(state.link_runtime.clone()), std::future::pending()).await.unwrap()
    });
    Server { base: format!("http://{addr}"), token: token.expect("first start creates an admin token"), _dir: TempDir(dir) }
}

fn rand_suffix() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64
}

impl Server {
    async fn call(&self, method: &str, path: &str, body: Option<Value>, token: Option<&str>) -> (u16, Value) {
        let c = reqwest::Client::new();
        let mut r = c.request(method.parse().unwrap(), format!("{}{path}", self.base)).timeout(Duration::from_secs(30));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        if let Some(b) = body {
            r = r.json(&b);
        }
        let resp = r.send().await.unwrap();
        let status = resp.status().as_u16();
        let text = resp.text().await.unwrap();
        (status, serde_json::from_str(&text).unwrap_or(Value::String(text)))
    }
    async fn op(&self, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
        self.call(method, path, body, Some(&self.token.clone())).await
    }
}

fn simcoe_rows() -> Value {
    json!([{"y": 1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}, {"y": -1.35, "x_start": 0.0, "x_end": 37.0, "spacing": 1.0}])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_is_required_and_roles_are_enforced() {
    let s = start().await;
    let (code, body) = s.call("GET", "/api/v1/health", None, None).await;
    assert_eq!((code, body["status"].as_str()), (200, Some("ok")));
    for (m, p) in [("GET", "/api/v1/orchards"), ("GET", "/api/v1/trials"), ("POST", "/api/v1/simulations"), ("GET", "/api/v1/robots")] {
        let (code, body) = s.call(m, p, None, None).await;
        assert_eq!(code, 401, "{m} {p}");
        assert_eq!(body["error"], "unauthorized");
        let (code, _) = s.call(m, p, None, Some("aros_op_wrong")).await;
        assert_eq!(code, 401);
    }
    let (code, robot) = s.op("POST", "/api/v1/robots", Some(json!({"name": "aros-1"}))).await;
    assert_eq!(code, 201);
    let robot_token = robot["token"].as_str().unwrap().to_string();
    let (code, body) = s.call("GET", "/api/v1/trials", None, Some(&robot_token)).await;
    assert_eq!(code, 403);
    assert!(body["message"].as_str().unwrap().contains("agent link"));
    let (code, _) = s.op("POST", "/api/v1/robots", Some(json!({"name": "aros-1"}))).await;
    assert_eq!(code, 409);
    // The OpenAPI document describes every endpoint, and every documented one exists.
    let (code, doc) = s.call("GET", "/api/openapi.json", None, None).await;
    assert_eq!(code, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for p in [
        "/api/v1/health",
        "/api/v1/orchards",
        "/api/v1/orchards/{id}",
        "/api/v1/paths",
        "/api/v1/paths/{id}",
        "/api/v1/robots",
        "/api/v1/robots/{id}",
        "/api/v1/robots/{id}/readiness",
        "/api/v1/robots/{id}/estop",
        "/api/v1/robots/{id}/release",
        "/api/v1/trials",
        "/api/v1/trials/{id}",
        "/api/v1/trials/{id}/stop",
        "/api/v1/trials/{id}/telemetry",
        "/api/v1/trials/{id}/series",
        "/api/v1/controllers",
        "/api/v1/controllers/{name}/validate",
        "/api/v1/estop",
        "/api/v1/comparisons",
        "/api/v1/simulations",
        "/api/v1/agent",
        "/api/v1/live",
    ] {
        assert!(paths.contains_key(p), "{p} undocumented");
    }
    for (p, ops) in paths {
        for m in ops.as_object().unwrap().keys() {
            let (code, body) = s.op(&m.to_uppercase(), &p.replace("{id}", "1").replace("{name}", "pd"), None).await;
            assert!(
                code != 404 || body["error"] == "not_found" && !body["message"].as_str().unwrap_or("").starts_with("no endpoint"),
                "{m} {p} is documented but not routed: {body}"
            );
        }
    }
    let (code, body) = s.op("GET", "/api/v1/nothing/here", None).await;
    assert_eq!((code, body["error"].as_str()), (404, Some("not_found")));
    // Every body the document describes is a typed schema: no free-form
    // object (a `serde_json::Value` body) and no empty schema anywhere.
    fn untyped(v: &Value, at: &str, found: &mut Vec<String>) {
        match v {
            Value::Object(o) => {
                let free = o.get("type") == Some(&json!("object")) && !o.contains_key("properties") && !o.contains_key("additionalProperties");
                if o.is_empty() || free {
                    found.push(at.to_string());
                }
                for (k, x) in o {
                    untyped(x, &format!("{at}/{k}"), found);
                }
            }
            Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| untyped(x, &format!("{at}/{i}"), found)),
            _ => {}
        }
    }
    let mut found = Vec::new();
    untyped(&doc, "", &mut found);
    assert!(found.is_empty(), "untyped schemas in the OpenAPI document: {found:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_a_4xx_naming_the_field() {
    let s = start().await;
    let (code, body) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "x", "rows": [{"y": 0.0, "x_start": 5.0, "x_end": 1.0, "spacing": 1.0}]}))).await;
    assert_eq!(code, 422);
    assert!(body["message"].as_str().unwrap().contains("rows[0]"), "{body}");
    let (code, body) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "x", "rowz": []}))).await;
    assert_eq!(code, 400);
    assert!(body["message"].as_str().unwrap().contains("rowz"), "{body}");
    // A typed body's error names where in the body it is.
    let polygon = json!({"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[[0.0, 0.0]]]}}]});
    let (code, body) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "x", "geojson": polygon}))).await;
    assert_eq!(code, 400);
    assert_eq!(body["field"], "geojson.features[0].geometry.type", "{body}");
    assert!(body["message"].as_str().unwrap().contains("Polygon"), "{body}");
    let (code, body) =
        s.op("POST", "/api/v1/simulations", Some(json!({"path_id": 1, "controllers": [{"controller": "nmpc", "params": {"weights": {"q": "heavy"}}}]}))).await;
    assert_eq!((code, body["field"].as_str()), (422, Some("controllers[0].params.weights.q")), "{body}");
    assert!(body["message"].as_str().unwrap().contains("`weights.q`"), "{body}");
    let (_, o) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": simcoe_rows()}))).await;
    // Uploaded path whose time goes backwards.
    let samples =
        json!([{"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0}, {"t": 0.0, "x": 0.1, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0}]);
    let (code, body) = s.op("POST", "/api/v1/paths", Some(json!({"name": "bad", "samples": samples}))).await;
    assert_eq!(code, 422);
    assert!(body["message"].as_str().unwrap().contains("samples[1].t"), "{body}");
    let fast =
        json!([{"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 1.5, "omega": 0.0}, {"t": 0.1, "x": 0.1, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0}]);
    let (code, body) = s.op("POST", "/api/v1/paths", Some(json!({"samples": fast}))).await;
    assert_eq!(code, 422);
    assert!(body["message"].as_str().unwrap().contains("limits"), "{body}");
    // A known path with the wrong method: JSON, naming the right one.
    let (code, body) = s.op("GET", "/api/v1/comparisons", None).await;
    assert_eq!(code, 405, "{body}");
    assert!(body["message"].as_str().unwrap().contains("POST"), "{body}");
    // A generator spec that would drive past the command limits.
    let (code, body) = s.op("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"max_speed": 3.0}}))).await;
    assert_eq!(code, 422, "{body}");
    assert!(body["message"].as_str().unwrap().contains("spec.max_speed"), "{body}");
    // CSV upload with a bad number.
    let c = reqwest::Client::new();
    let r = c
        .post(format!("{}/api/v1/paths?name=csv", s.base))
        .bearer_auth(&s.token)
        .header("Content-Type", "text/csv")
        .body("t,x,y,theta,v,omega\n0,0,0,0,0.5,0\n0.04,abc,0,0,0.5,0\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 422);
    assert!(r.text().await.unwrap().contains("row 3"));
    // Unknown controller and invalid parameters are refused before anything starts.
    let (_, p) = s.op("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 60.0}}))).await;
    let (code, body) = s.op("POST", "/api/v1/simulations", Some(json!({"path_id": p["id"], "controllers": ["pd", "lqr"]}))).await;
    assert_eq!(code, 422);
    assert!(body["message"].as_str().unwrap().contains("controllers[1]"));
    let (code, body) =
        s.op("POST", "/api/v1/simulations", Some(json!({"path_id": p["id"], "controllers": [{"controller": "smc", "params": {"lambda_y": 3}}]}))).await;
    assert_eq!(code, 422);
    assert!(body["message"].as_str().unwrap().contains("lambda_y"));
    let (_, trials) = s.op("GET", "/api/v1/trials", None).await;
    assert_eq!(trials.as_array().unwrap().len(), 0, "nothing may start when a request is refused");
    // Oversized body.
    let big = "x".repeat(2 << 20);
    let (code, body) = s.op("POST", "/api/v1/orchards", Some(json!({"name": big}))).await;
    assert_eq!(code, 413, "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulations_store_the_agents_metrics_and_telemetry_and_compare() {
    let s = start().await;
    let (code, o) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": simcoe_rows()}))).await;
    assert_eq!(code, 201);
    assert_eq!(o["type"], "FeatureCollection");
    let trees = o["features"].as_array().unwrap().iter().filter(|f| f["properties"]["kind"] == "tree").count();
    assert_eq!(trees, 76);
    let lonlat = &o["features"][0]["geometry"]["coordinates"][0];
    assert!((lonlat[1].as_f64().unwrap() - 42.858).abs() < 0.01 && (lonlat[0].as_f64().unwrap() + 80.266).abs() < 0.01);
    let (code, p) = s.op("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "name": "short", "spec": {"target_duration": 120.0}}))).await;
    assert_eq!(code, 201, "{p}");
    let (code, sim) = s.op("POST", "/api/v1/simulations", Some(json!({"path_id": p["id"], "controllers": ["pd", "clf"], "seed": 4}))).await;
    assert_eq!(code, 202, "{sim}");
    let ids: Vec<i64> = sim["trial_ids"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    let mut done = Vec::new();
    for id in &ids {
        let mut t = Value::Null;
        for _ in 0..600 {
            let (_, v) = s.op("GET", &format!("/api/v1/trials/{id}"), None).await;
            t = v;
            if t["status"] == "completed" || t["status"] == "failed" {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert_eq!(t["status"], "completed", "{t}");
        done.push(t);
    }
    // The stored metrics equal what the agent's own trial runner computes.
    let orchard = Orchard { name: "Simcoe".into(), rows: serde_json::from_value(simcoe_rows()).unwrap(), origin: None };
    let path = Path::orchard(&orchard, &PathSpec { target_duration: 120.0, ..Default::default() });
    let local = run_trial_on(&TrialConfig { controller: ControllerParams::default_for(ControllerKind::Pd), seed: 4, ..Default::default() }, &path, &mut |_| {})
        .unwrap();
    let stored: aros_agent::metrics::TrialMetrics = serde_json::from_value(done[0]["metrics"].clone()).unwrap();
    assert_eq!(stored.rmse, local.metrics.rmse);
    assert_eq!(stored.iac, local.metrics.iac);
    assert_eq!(done[0]["telemetry_samples"].as_u64().unwrap() as usize, local.records.len());
    // Telemetry as CSV: one row per sample, no gaps, no duplicates.
    let csv = reqwest::Client::new()
        .get(format!("{}/api/v1/trials/{}/telemetry?format=csv", s.base, ids[0]))
        .bearer_auth(&s.token)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let seqs: Vec<usize> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(seqs, (0..local.records.len()).collect::<Vec<_>>());
    // MCAP in the ROS 2 profile (tests/mcap.rs reads it in depth): CDR
    // channels with ros2msg schemas, Foxglove's as JSON; per-sample ones
    // have a message per sample.
    let bytes = reqwest::Client::new()
        .get(format!("{}/api/v1/trials/{}/telemetry?format=mcap", s.base, ids[0]))
        .bearer_auth(&s.token)
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let mut topics = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        match m.channel.message_encoding.as_str() {
            "cdr" => assert_eq!(schema.encoding, "ros2msg"),
            "json" => {
                assert_eq!(schema.encoding, "jsonschema");
                serde_json::from_slice::<Value>(&m.data).unwrap();
            }
            other => panic!("{other}"),
        }
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(topics.len(), 10, "{topics:?}");
    for t in ["/aros/odometry", "/tf", "/cmd_vel", "/aros/reference", "/aros/tracking_error", "/aros/ground_truth", "/aros/location", "/aros/record"] {
        assert_eq!(topics[t], local.records.len(), "{t}");
    }
    let (code, _) = s.op("GET", &format!("/api/v1/trials/{}/telemetry?format=xlsx", ids[0]), None).await;
    assert_eq!(code, 422);
    // Filters.
    let (_, list) = s.op("GET", "/api/v1/trials?controller=clf&status=completed", None).await;
    assert_eq!(list.as_array().unwrap().len(), 1);
    // Comparison against the PD baseline.
    let (code, cmp) = s.op("POST", "/api/v1/comparisons", Some(json!({"trial_ids": ids, "baseline": ids[0]}))).await;
    assert_eq!(code, 200, "{cmp}");
    let rows = cmp["trials"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["improvement_pct"]["rmse_sum"], 0.0);
    let clf_sum = rows[1]["rmse"]["sum"].as_f64().unwrap();
    let pd_sum = rows[0]["rmse"]["sum"].as_f64().unwrap();
    assert!((rows[1]["improvement_pct"]["rmse_sum"].as_f64().unwrap() - (pd_sum / clf_sum - 1.0) * 100.0).abs() < 1e-9);
    assert!(rows[1]["tturn"]["small"].is_number());
    let truth_sum = |r: &Value| r["rmse_truth"]["sum"].as_f64().unwrap();
    let imp = rows[1]["improvement_pct"]["rmse_truth"]["sum"].as_f64().unwrap();
    assert!((imp - (truth_sum(&rows[0]) / truth_sum(&rows[1]) - 1.0) * 100.0).abs() < 1e-9);
    assert_eq!(cmp["baseline_runs"], json!([ids[0]]));
    // With the baseline's controller over two seeds, improvements are over
    // their mean: its own runs straddle zero, and CLF's is against the mean.
    let (code, again) = s.op("POST", "/api/v1/simulations", Some(json!({"path_id": p["id"], "controllers": ["pd"], "seed": 5}))).await;
    assert_eq!(code, 202, "{again}");
    let pd5 = again["trial_ids"][0].as_i64().unwrap();
    for _ in 0..600 {
        let (_, v) = s.op("GET", &format!("/api/v1/trials/{pd5}"), None).await;
        if v["status"] != "queued" && v["status"] != "running" {
            assert_eq!(v["status"], "completed", "{v}");
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (code, cmp) = s.op("POST", "/api/v1/comparisons", Some(json!({"trial_ids": [ids[0], ids[1], pd5], "baseline": ids[0]}))).await;
    assert_eq!(code, 200, "{cmp}");
    assert_eq!(cmp["baseline_runs"], json!([ids[0], pd5]));
    let rows = cmp["trials"].as_array().unwrap();
    let sum = |i: usize| rows[i]["rmse"]["sum"].as_f64().unwrap();
    let imp = |i: usize| rows[i]["improvement_pct"]["rmse_sum"].as_f64().unwrap();
    let pd_mean = (sum(0) + sum(2)) / 2.0;
    assert!((imp(1) - (pd_mean / sum(1) - 1.0) * 100.0).abs() < 1e-9);
    assert!((imp(0) - (pd_mean / sum(0) - 1.0) * 100.0).abs() < 1e-9);
    assert!(imp(0) * imp(2) <= 0.0, "the baseline's own runs lie on either side of their mean: {} {}", imp(0), imp(2));
    // Plot series: columns of equal length, decimated by an even stride, and
    // the tracking error is Eq. (5) of the estimate against the reference.
    let (code, ser) = s.op("GET", &format!("/api/v1/trials/{}/series?points=100", ids[0]), None).await;
    assert_eq!(code, 200, "{ser}");
    let stride = ser["stride"].as_u64().unwrap() as usize;
    assert_eq!(stride, local.records.len().div_ceil(100));
    let n = ser["t"].as_array().unwrap().len();
    assert!((90..=100).contains(&n), "{n} points");
    for k in ["x", "y", "x_est", "x_ref", "e_x", "e_y", "e_theta", "v_cmd", "omega_cmd", "v_ref", "omega_ref", "solve_us", "segment"] {
        assert_eq!(ser[k].as_array().unwrap().len(), n, "{k}");
    }
    let r = &local.records[stride * 7];
    let e = aros_agent::tracking::TrackingError::between(&r.estimate, &r.reference.pose());
    assert!((ser["t"][7].as_f64().unwrap() - r.t).abs() < 1e-4);
    assert!((ser["e_y"][7].as_f64().unwrap() - e.y).abs() < 1e-4);
    let (code, body) = s.op("GET", &format!("/api/v1/trials/{}/series?points=1", ids[0]), None).await;
    assert_eq!((code, body["field"].as_str()), (422, Some("points")));
    // Stopping a finished trial is a conflict; comparing an unknown one is a 404.
    let (code, _) = s.op("POST", &format!("/api/v1/trials/{}/stop", ids[0]), None).await;
    assert_eq!(code, 409);
    let (code, _) = s.op("POST", "/api/v1/comparisons", Some(json!({"trial_ids": [999]}))).await;
    assert_eq!(code, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controllers_list_table1_and_validation_names_the_field() {
    let s = start().await;
    let (code, list) = s.op("GET", "/api/v1/controllers", None).await;
    assert_eq!(code, 200);
    let by = |n: &str| list.as_array().unwrap().iter().find(|c| c["name"] == n).cloned().unwrap();
    assert_eq!(list.as_array().unwrap().len(), 6);
    assert_eq!(by("pd")["defaults"]["k_px"], 0.8);
    assert_eq!(by("nmpc")["defaults"]["weights"]["q"], json!([1.0, 1.0, 1.3]));
    assert_eq!(by("mpsmc")["defaults"]["lambda_theta"], 0.7);
    assert!(by("pd")["table1"].as_array().unwrap().contains(&json!("k_dtheta")));
    // Every default set validates as it is.
    for c in list.as_array().unwrap() {
        let (code, body) = s.op("POST", &format!("/api/v1/controllers/{}/validate", c["name"].as_str().unwrap()), Some(c["defaults"].clone())).await;
        assert_eq!(code, 200, "{} {body}", c["name"]);
    }
    for (ctrl, params, field) in [
        ("pd", json!({"k_px": -1.0}), "params.k_px"),
        ("nmpc", json!({"weights": {"q": [1.0, 0.0, 1.3], "r": [0.5, 0.5]}}), "params.weights.q[1]"),
        ("mpsmc", json!({"lambda_y": 1.5}), "params.lambda_y"),
        ("tbnmpc", json!({"horizon": 0}), "params.horizon"),
    ] {
        let (code, body) = s.op("POST", &format!("/api/v1/controllers/{ctrl}/validate"), Some(params)).await;
        assert_eq!(code, 422, "{ctrl} {body}");
        assert_eq!(body["field"], field, "{body}");
    }
    let (code, body) = s.op("POST", "/api/v1/controllers/lqr/validate", Some(json!({}))).await;
    assert_eq!((code, body["field"].as_str()), (422, Some("controller")));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fleet_estop_latches_every_robot() {
    let s = start().await;
    for name in ["a", "b"] {
        let (code, _) = s.op("POST", "/api/v1/robots", Some(json!({"name": name}))).await;
        assert_eq!(code, 201);
    }
    let (code, body) = s.op("POST", "/api/v1/estop", Some(json!({}))).await;
    assert_eq!(code, 200, "{body}");
    assert_eq!(body["latched"], json!([1, 2]));
    assert_eq!(body["delivered"], json!([]), "neither robot is online");
    let (_, robots) = s.op("GET", "/api/v1/robots", None).await;
    assert!(robots.as_array().unwrap().iter().all(|r| r["estop"] == true));
    let (code, _) = s.op("POST", "/api/v1/robots/1/release", None).await;
    assert_eq!(code, 200);
    let (_, robots) = s.op("GET", "/api/v1/robots", None).await;
    assert_eq!(robots[0]["estop"], false);
    assert_eq!(robots[1]["estop"], true, "release is per robot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_is_served_at_the_root_and_says_when_it_is_not_built() {
    let s = start().await;
    let get = |p: &str| reqwest::Client::new().get(format!("{}{p}", s.base)).send();
    let r = get("/").await.unwrap();
    assert_eq!(r.status().as_u16(), 503);
    assert!(r.text().await.unwrap().contains("npm --prefix web run build"));
    // Unknown API paths stay JSON 404s, not the dashboard.
    let r = get("/api/v1/nothing").await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    assert_eq!(r.json::<Value>().await.unwrap()["error"], "not_found");
    // Once built, its files are served.
    let dir = s._dir.0.join("no-dashboard");
    std::fs::create_dir_all(dir.join("assets")).unwrap();
    std::fs::write(dir.join("index.html"), "<!doctype html><title>AROS</title>").unwrap();
    std::fs::write(dir.join("assets/app.js"), "export {};").unwrap();
    let r = get("/").await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(r.text().await.unwrap().contains("<title>AROS</title>"));
    let r = get("/assets/app.js").await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(r.headers()["content-type"].to_str().unwrap().contains("javascript"));
    assert_eq!(get("/assets/missing.js").await.unwrap().status().as_u16(), 404);
}

/// An orchard uploaded as GeoJSON far from Simcoe keeps its own map frame:
/// it reads back where it was drawn, gets a path in its frame, and a
/// simulation of that path drives in it (the server passes the orchard to
/// the runner; `robot-agent/tests/world.rs` checks the GNSS fixes).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_geojson_orchard_elsewhere_gets_its_own_frame_path_and_simulation() {
    let s = start().await;
    let (lat0, lon0): (f64, f64) = (51.9851, 5.6637);
    // Two east–west rows 2.7 m apart and 37 m long at Wageningen.
    let dlat = 2.7 / 111_320.0;
    let dlon = 37.0 / (111_320.0 * lat0.to_radians().cos());
    let row = |lat: f64| json!({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[lon0, lat], [lon0 + dlon, lat]]}, "properties": {"spacing": 1.0}});
    let g = json!({"type": "FeatureCollection", "features": [row(lat0), row(lat0 - dlat)]});
    let (code, o) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "Wageningen", "geojson": g}))).await;
    assert_eq!(code, 201, "{o}");
    assert!((o["properties"]["origin"]["lat"].as_f64().unwrap() - lat0).abs() < 1e-9, "{}", o["properties"]);
    let tree = o["features"].as_array().unwrap().iter().find(|f| f["properties"]["kind"] == "tree").unwrap();
    let c = &tree["geometry"]["coordinates"];
    assert!((c[0].as_f64().unwrap() - lon0).abs() < 1e-5 && (c[1].as_f64().unwrap() - lat0).abs() < 1e-5, "trees read back where drawn: {c}");
    let rows = o["properties"]["rows"].as_array().unwrap();
    assert!(
        rows.iter().all(|r| r["y"].as_f64().unwrap().abs() < 5.0 && r["x_start"].as_f64().unwrap().abs() < 1.0),
        "rows in the orchard's own frame: {rows:?}"
    );
    let (code, p) = s.op("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 120.0}}))).await;
    assert_eq!(code, 201, "{p}");
    let (code, v) = s.op("POST", "/api/v1/simulations", Some(json!({"path_id": p["id"], "controllers": ["pd"]}))).await;
    assert_eq!(code, 202, "{v}");
    let id = v["trial_ids"][0].as_i64().unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    let t = loop {
        let (_, t) = s.op("GET", &format!("/api/v1/trials/{id}"), None).await;
        if t["status"] != "queued" && t["status"] != "running" || std::time::Instant::now() > deadline {
            break t;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(t["status"], "completed", "{t}");
    assert!(t["metrics"]["rmse"]["sum"].as_f64().unwrap() < 1.0, "it tracks its path: {}", t["metrics"]["rmse"]);
}

/// A robot's settings are its readiness limits: changed by name, checked
/// like every parameter, audited; the readiness answer of a robot that
/// never connected names every check it fails.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_settings_are_validated_and_set_the_readiness_limits() {
    let s = start().await;
    let (code, r) = s.op("POST", "/api/v1/robots", Some(json!({"name": "row-3"}))).await;
    assert_eq!(code, 201, "{r}");
    let id = r["id"].as_i64().unwrap();
    let (_, robot) = s.op("GET", &format!("/api/v1/robots/{id}"), None).await;
    assert_eq!(robot["settings"]["start_tolerance_m"], 0.5);
    assert_eq!(robot["settings"]["rtk_hold_s"], 5.0);
    // Out of range is 422, an unknown name a 400 (the body does not parse); each names the field.
    for (body, field, status) in [
        (json!({"settings": {"start_tolerance_m": -1.0}}), "start_tolerance_m", 422),
        (json!({"settings": {"min_battery": 2.0}}), "min_battery", 422),
        (json!({"settings": {"start_tolerance": 1.0}}), "start_tolerance", 400),
    ] {
        let (code, e) = s.op("PATCH", &format!("/api/v1/robots/{id}"), Some(body.clone())).await;
        assert_eq!(code, status, "{body}: {e}");
        assert!(e["message"].as_str().unwrap().contains(field), "{body}: {e}");
    }
    let (code, robot) = s.op("PATCH", &format!("/api/v1/robots/{id}"), Some(json!({"settings": {"start_tolerance_m": 1.5, "rtk_hold_s": 2.0}}))).await;
    assert_eq!(code, 200, "{robot}");
    assert_eq!((robot["settings"]["start_tolerance_m"].as_f64(), robot["settings"]["rtk_hold_s"].as_f64()), (Some(1.5), Some(2.0)));
    assert_eq!(robot["settings"]["start_tolerance_deg"], 15.0, "the others keep theirs");
    let (code, _) = s.op("PATCH", "/api/v1/robots/999", Some(json!({"settings": {}}))).await;
    assert_eq!(code, 404);
    let (_, paths) = s.op("GET", "/api/v1/paths", None).await;
    let (_, o) = s.op("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": aros_agent::orchard::Orchard::simcoe().rows}))).await;
    let path = match paths.as_array().and_then(|a| a.first()) {
        Some(p) => p["id"].as_i64().unwrap(),
        None => s.op("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 60.0}}))).await.1["id"].as_i64().unwrap(),
    };
    let (code, ready) = s.op("GET", &format!("/api/v1/robots/{id}/readiness?path_id={path}"), None).await;
    assert_eq!(code, 200, "{ready}");
    assert_eq!(ready["ready"], false);
    let failing: Vec<&str> = ready["checks"].as_array().unwrap().iter().filter(|c| c["pass"] == false).map(|c| c["check"].as_str().unwrap()).collect();
    assert!(failing.contains(&"link") && failing.contains(&"rtk_fix") && failing.contains(&"start_position"), "{ready}");
    let pos = ready["checks"].as_array().unwrap().iter().find(|c| c["check"] == "start_position").unwrap();
    assert!(pos["message"].as_str().unwrap().contains("no status from the robot yet"), "{pos}");
    let (code, e) = s.op("GET", &format!("/api/v1/robots/{id}/readiness?path_id=999"), None).await;
    assert_eq!(code, 404, "{e}");
    // The robot's readiness and the service's own (/api/v1/health/ready) are two schemas, not one name.
    let (_, doc) = s.call("GET", "/api/openapi.json", None, None).await;
    let schemas = &doc["components"]["schemas"];
    assert!(schemas["RobotReadiness"]["properties"]["checks"].is_object() && schemas["Readiness"].is_object(), "{}", schemas["Readiness"]);
    let answer = &doc["paths"]["/api/v1/robots/{id}/readiness"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]["$ref"];
    assert_eq!(answer, "#/components/schemas/RobotReadiness");
    let (_, log) = s.op("GET", "/api/v1/audit", None).await;
    let set = log.as_array().unwrap().iter().find(|a| a["action"] == "robot_settings").expect("audited").clone();
    assert!(set["detail"].as_str().unwrap().contains("start_tolerance_m = 1.5"), "{set}");
}
