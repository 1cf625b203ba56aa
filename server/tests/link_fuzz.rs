//! A bounded fuzz run of the agent link against an in-process server on
//! loopback: sequences of forged, malformed and hostile messages (huge and
//! repeated seqs, other robots' trials, wrong totals and states, garbage,
//! truncated JSON). Whatever arrives, the server keeps answering, every
//! reply is a protocol v1 message, an ack never claims a sample that was not
//! sent, and a completed trial holds exactly 0..total.

use aros_agent::link::ServerMsg;
use aros_server::{build_app, Config};
use futures_util::{SinkExt, StreamExt};
use proptest::prelude::*;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const ADMIN: &str = "aros_op_fuzz";

struct Fixture {
    rt: tokio::runtime::Runtime,
    port: u16,
}

fn fixture() -> &'static Fixture {
    static F: std::sync::OnceLock<Fixture> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        // A static outlives the test and is never dropped: one fixed
        // directory under cargo's target/tmp, cleared at each start, keeps
        // runs from piling up.
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("aros-link-fuzz");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = Config {
            db: dir.join("aros.db").to_string_lossy().into(),
            listen: "127.0.0.1:0".into(),
            admin_token: Some(ADMIN.into()),
            admin_password: None,
            demo: false,
            demo_robots: 0,
            time_scale: 1.0,
            max_connections: 512,
            web_dir: Some(dir.join("none")),
            log_format: Default::default(),
            tls_cert: None,
            tls_key: None,
            metrics_listen: None,
        };
        let port = rt.block_on(async {
            let (app, _, state) = build_app(&config).await.unwrap();
            let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            let port = l.local_addr().unwrap().port();
            tokio::spawn(aros_server::http::listener::serve(l, app, Default::default(), Some(state.link_runtime.clone()), std::future::pending()));
            port
        });
        Fixture { rt, port }
    })
}

async fn call(port: u16, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let mut r =
        reqwest::Client::new().request(method.parse().unwrap(), format!("http://127.0.0.1:{port}{path}")).bearer_auth(ADMIN).timeout(Duration::from_secs(20));
    if let Some(b) = body {
        r = r.json(&b);
    }
    let resp = r.send().await.unwrap();
    let s = resp.status().as_u16();
    let t = resp.text().await.unwrap();
    (s, serde_json::from_str(&t).unwrap_or(Value::String(t)))
}

#[derive(Debug, Clone)]
enum Op {
    Telemetry { own: bool, seqs: Vec<u64> },
    End { state: &'static str, total: u64 },
    Hello { protocol: u32, held: Option<Vec<i64>> },
    Garbage(String),
    Truncated(usize),
}

fn seq() -> impl Strategy<Value = u64> {
    prop_oneof![8 => 0u64..40, 1 => Just(1u64 << 63), 1 => Just(u64::MAX), 1 => (1u64 << 62)..(1u64 << 63)]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => prop::collection::vec(seq(), 0..30).prop_map(|seqs| Op::Telemetry { own: true, seqs }),
        1 => prop::collection::vec(seq(), 1..5).prop_map(|seqs| Op::Telemetry { own: false, seqs }),
        2 => (prop::sample::select(vec!["completed", "stopped", "failed", "interrupted", "running", "bogus"]), prop_oneof![0u64..45, Just(u64::MAX)])
            .prop_map(|(state, total)| Op::End { state, total }),
        1 => (0u32..3, prop::option::of(prop::collection::vec(-2i64..5, 0..3))).prop_map(|(protocol, held)| Op::Hello { protocol, held }),
        1 => "[ -~]{0,80}".prop_map(Op::Garbage),
        1 => (1usize..60).prop_map(Op::Truncated),
    ]
}

fn record(t: f64) -> Value {
    json!({"t": t, "truth": {"x": 0.0, "y": 0.0, "theta": 0.0}, "truth_twist": {"v": 0.0, "omega": 0.0},
        "estimate": {"x": 0.0, "y": 0.0, "theta": 0.0}, "reference": {"t": t, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "omega": 0.0},
        "command": {"v": 0.0, "omega": 0.0}, "segment": "straight", "fix": 4, "control_step": false, "status": "ok", "solve_us": 0.0, "iterations": 0, "slip": 0.0})
}

fn encode(op: &Op, trial: i64, other: i64) -> String {
    match op {
        Op::Telemetry { own, seqs } => {
            let samples: Vec<Value> = seqs.iter().map(|s| json!({"seq": s, "record": record((*s % 100_000) as f64 * 0.04)})).collect();
            json!({"type": "telemetry", "trial_id": if *own { trial } else { other }, "samples": samples}).to_string()
        }
        Op::End { state, total } => {
            let live = json!({"x": 0.0, "y": 0.0, "theta": 0.0, "fix": 4, "estop": false, "trial_id": null, "progress": 1.0, "error": [0.0, 0.0, 0.0], "command": [0.0, 0.0], "reference": [0.0, 0.0], "solve_us": 0.0});
            json!({"type": "status", "live": live, "trial": {"trial_id": trial, "state": state, "total_samples": total, "reason": "fuzz"}}).to_string()
        }
        Op::Hello { protocol, held } => {
            let mut h =
                json!({"type": "hello", "protocol": protocol, "robot": "fuzz", "capabilities": {"controllers": [], "motors": "sim", "time_scale": 1.0}});
            if let Some(held) = held {
                h["trials"] = json!(held.iter().map(|k| if *k < 0 { *k } else { trial + k }).collect::<Vec<_>>());
            }
            h.to_string()
        }
        Op::Garbage(g) => g.clone(),
        Op::Truncated(n) => {
            let full = encode(&Op::Telemetry { own: true, seqs: vec![0, 1] }, trial, other);
            full[..(*n).min(full.len() - 1)].to_string()
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, max_shrink_iters: 32, ..ProptestConfig::default() })]

    #[test]
    fn any_message_sequence_leaves_the_server_consistent(ops in prop::collection::vec(op(), 1..20)) {
        let f = fixture();
        let port = f.port;
        f.rt.block_on(async move {
            let name = format!("fz{}", std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos());
            let (_, r) = call(port, "POST", "/api/v1/robots", Some(json!({"name": name}))).await;
            let (robot, token) = (r["id"].as_i64().unwrap(), r["token"].as_str().unwrap().to_string());
            let samples: Vec<Value> = (0..=50).map(|i| json!({"t": i as f64 * 0.04, "x": i as f64 * 0.02, "y": 0.0, "theta": 0.0, "v": 0.5, "omega": 0.0})).collect();
            let (_, p) = call(port, "POST", "/api/v1/paths", Some(json!({"name": "fuzz", "samples": samples}))).await;
            let mut req = format!("ws://127.0.0.1:{port}/api/v1/agent").into_client_request().unwrap();
            req.headers_mut().insert("Authorization", format!("Bearer {token}").parse().unwrap());
            let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
            ws.send(Message::Text(json!({"type": "hello", "protocol": 1, "robot": "fuzz", "capabilities": {"controllers": [], "motors": "sim", "time_scale": 1.0}}).to_string().into())).await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
            let (code, t) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": p["id"], "controller": "pd", "force": true}))).await;
            assert_eq!(code, 201, "{t}");
            let trial = t["id"].as_i64().unwrap();
            let mut sent = BTreeSet::new();
            let mut closed = false;
            for op in &ops {
                if let Op::Telemetry { own: true, seqs } = op {
                    sent.extend(seqs.iter().copied().filter(|s| *s <= i64::MAX as u64));
                }
                if ws.send(Message::Text(encode(op, trial, 1).into())).await.is_err() {
                    closed = true;
                    break;
                }
            }
            // Read every reply until the link goes quiet.
            let mut max_ack = None;
            while let (false, Ok(next)) = (closed, tokio::time::timeout(Duration::from_millis(400), ws.next()).await) {
                match next {
                    Some(Ok(Message::Text(text))) => {
                        let m: ServerMsg = serde_json::from_str(&text).unwrap_or_else(|e| panic!("not a protocol v1 message ({e}): {text}"));
                        if let ServerMsg::Ack { trial_id, upto } = m {
                            if trial_id == trial {
                                max_ack = max_ack.max(Some(upto));
                            }
                        }
                    }
                    Some(Ok(_)) => {}
                    _ => break,
                }
            }
            if let Some(upto) = max_ack {
                assert!((0..=upto).all(|s| sent.contains(&s)), "ack {upto} claims samples never sent: {sent:?}");
            }
            let (code, h) = call(port, "GET", "/api/v1/health", None).await;
            assert_eq!(code, 200, "{h}");
            let (_, t) = call(port, "GET", &format!("/api/v1/trials/{trial}"), None).await;
            let stored = t["telemetry_samples"].as_u64().unwrap();
            assert!(stored as usize <= sent.len(), "{t}");
            if t["status"] == "completed" {
                assert!((0..stored).all(|s| sent.contains(&s)), "a completed trial holds exactly 0..total: {t}");
            }
            assert!(matches!(t["status"].as_str(), Some("queued" | "running" | "completed" | "stopped" | "failed" | "interrupted")), "{t}");
        });
    }
}
