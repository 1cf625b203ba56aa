//! Two `aros-server` replicas on one real PostgreSQL (scripts/test.sh
//! starts it and sets `AROS_TEST_POSTGRES`; without it these tests are
//! ignored, and `--include-ignored` fails them with a clear message).
//!
//! Agents hold their links with replica A. An operator on replica B sees
//! them online, starts a trial, watches its live status over B's live
//! socket and e-stops it; the commands and events cross replicas through
//! `LISTEN/NOTIFY`. The e-stop's latency across replicas is measured at
//! the agent's end of the link.

#[path = "../../tests/common/mod.rs"]
mod common;

use common::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

fn postgres() -> String {
    std::env::var(aros_server::store::db::TEST_POSTGRES).expect("AROS_TEST_POSTGRES: run scripts/test.sh, or start one with scripts/postgres.sh")
}

/// A socket to `path` with a bearer token.
async fn socket(port: u16, path: &str, token: &str) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>> {
    let mut req = format!("ws://127.0.0.1:{port}{path}").into_client_request().unwrap();
    req.headers_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
    tokio_tungstenite::connect_async(req).await.unwrap().0
}

/// The next text message satisfying `pred` within `timeout`.
async fn next_where(
    ws: &mut tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
    timeout: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Option<Value> {
    tokio::time::timeout(timeout, async {
        while let Some(Ok(m)) = ws.next().await {
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap_or(Value::Null);
                if pred(&v) {
                    return Some(v);
                }
            }
        }
        None
    })
    .await
    .ok()
    .flatten()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: scripts/test.sh runs it with AROS_TEST_POSTGRES"]
async fn an_operator_on_one_replica_runs_watches_and_estops_a_robot_held_by_another() {
    let _ = postgres();
    let dir = temp_dir("replicas");
    let db = dir.join("aros.db");
    let (a, b) = (free_port(), free_port());
    // A holds the demo robot's link; B has no agents at all.
    let _ra = server(&db, a, 1, 25.0);
    let _rb = server_with(&db, b, 1.0, &[]);
    let robots = wait_for(b, "/api/v1/robots", Duration::from_secs(30), |v| v[0]["link"] == "online").await;
    let robot = robots[0]["id"].as_i64().unwrap();

    // B's live socket and a Foxglove client on B, then a trial started on B.
    let mut live = socket(b, "/api/v1/live", TOKEN).await;
    let mut fox = {
        let mut req = format!("ws://127.0.0.1:{b}/api/v1/foxglove?robot_id={robot}").into_client_request().unwrap();
        req.headers_mut().insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        req.headers_mut().insert("sec-websocket-protocol", "foxglove.websocket.v1".parse().unwrap());
        tokio_tungstenite::connect_async(req).await.unwrap().0
    };
    let adv = next_where(&mut fox, Duration::from_secs(10), |v| v["op"] == "advertise").await.expect("advertise");
    let odometry = adv["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/aros/odometry").unwrap()["id"].clone();
    fox.send(Message::Text(json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": odometry}]}).to_string().into())).await.unwrap();
    // The demo robot is parked at the path's start: ready once its RTK fix has held.
    wait_for(b, &format!("/api/v1/robots/{robot}/readiness?path_id=2"), Duration::from_secs(30), |v| v["ready"] == true).await;
    let (code, t) = call(b, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": 2, "controller": "pd"}))).await;
    assert_eq!(code, 201, "{t}");
    let trial = t["id"].as_i64().unwrap();
    // Its live status (from the agent on A) reaches B's dashboards.
    let status = next_where(&mut live, Duration::from_secs(30), |v| {
        v["type"] == "status" && v["robot_id"] == robot && v["live"]["trial_id"] == trial && v["live"]["progress"].as_f64().unwrap_or(0.0) > 0.01
    })
    .await;
    assert!(status.is_some(), "B's live socket saw no status of the trial running on A");
    let samples = next_where(&mut live, Duration::from_secs(10), |v| v["type"] == "samples" && v["trial_id"] == trial).await;
    assert!(samples.is_some_and(|s| !s["samples"].as_array().unwrap().is_empty()), "B's live socket saw no samples");
    // ... and the Foxglove client on B gets the robot's estimate from A.
    let frame = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = fox.next().await {
            if let Message::Binary(b) = m {
                return Some(b);
            }
        }
        None
    })
    .await
    .ok()
    .flatten()
    .expect("a Foxglove frame on B of the robot on A");
    assert_eq!((frame[0], u32::from_le_bytes(frame[1..5].try_into().unwrap())), (1, 1), "Message Data of subscription 1");
    let odom: aros_agent::ros2_msgs::Odometry = aros_agent::ros2_msgs::from_cdr(&frame[13..]).unwrap();
    assert_eq!(odom.header.frame_id, "map");
    let running = wait_for(b, &format!("/api/v1/trials/{trial}"), Duration::from_secs(10), |v| v["status"] == "running").await;
    assert_eq!(running["robot_id"], robot);

    // The e-stop on B stops the run on A: the agent reports it latched, and
    // the trial ends stopped, as B sees it.
    let pressed = Instant::now();
    let (code, r) = call(b, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!((code, r["delivered"].as_bool()), (200, Some(true)), "{r}");
    let latched = next_where(&mut live, Duration::from_secs(10), |v| v["type"] == "status" && v["robot_id"] == robot && v["live"]["estop"] == true).await;
    assert!(latched.is_some(), "the agent on A did not report the e-stop pressed on B");
    let round_trip = pressed.elapsed();
    let done = wait_for(b, &format!("/api/v1/trials/{trial}"), Duration::from_secs(30), |v| v["status"] != "running" && v["status"] != "queued").await;
    assert_eq!(done["status"], "stopped", "{done}");
    assert!(done["error"].as_str().unwrap_or("").contains("e-stop"), "{done}");
    eprintln!("e-stop on replica B to the agent's latched status on B, through replica A: {:.1} ms", round_trip.as_secs_f64() * 1e3);
    assert!(round_trip < Duration::from_secs(3), "{round_trip:?}");
    // Latched on both replicas; released on A, seen on B.
    assert_eq!(call(a, "GET", &format!("/api/v1/robots/{robot}"), None).await.1["estop"], true);
    let (code, _) = call(a, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
    assert_eq!(code, 200);
    let released = next_where(&mut live, Duration::from_secs(10), |v| v["type"] == "estop" && v["robot_id"] == robot && v["estop"] == false).await;
    assert!(released.is_some(), "A's release event did not reach B");

    // A simulation runs where it was queued (A); a stop pressed on B cancels
    // and seals it there, so it can be deleted.
    let (code, v) =
        call(a, "POST", "/api/v1/simulations", Some(json!({"path_id": 1, "controllers": [{"controller": "nmpc", "params": {"horizon": 200}}]}))).await;
    assert_eq!(code, 202, "{v}");
    let sim = v["trial_ids"][0].as_i64().unwrap();
    wait_for(b, &format!("/api/v1/trials/{sim}"), Duration::from_secs(30), |v| v["status"] == "running").await;
    let (code, v) = call(b, "POST", &format!("/api/v1/trials/{sim}/stop"), None).await;
    assert_eq!(code, 200, "{v}");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let (code, d) = call(b, "DELETE", &format!("/api/v1/trials/{sim}"), None).await;
        if code == 200 {
            break;
        }
        assert!(Instant::now() < deadline, "the simulation stopped on B was never sealed on A: {code} {d}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: scripts/test.sh runs it with AROS_TEST_POSTGRES"]
async fn estop_latency_across_replicas_is_measured_at_the_agent() {
    let _ = postgres();
    let dir = temp_dir("replica-latency");
    let db = dir.join("aros.db");
    let (a, b) = (free_port(), free_port());
    let _ra = server_with(&db, a, 1.0, &[]);
    let _rb = server_with(&db, b, 1.0, &[]);
    let (code, r) = call(b, "POST", "/api/v1/robots", Some(json!({"name": "row-3"}))).await;
    assert_eq!(code, 201, "{r}");
    let (robot, token) = (r["id"].as_i64().unwrap(), r["token"].as_str().unwrap().to_string());
    // A v1 peer on A: hello, then it reads what the server sends.
    let mut agent = socket(a, "/api/v1/agent", &token).await;
    let hello = json!({"type": "hello", "protocol": 1, "robot": "row-3", "capabilities": {"controllers": ["pd"], "motors": "test", "time_scale": 1.0}});
    agent.send(Message::Text(hello.to_string().into())).await.unwrap();
    wait_for(b, &format!("/api/v1/robots/{robot}"), Duration::from_secs(10), |v| v["link"] == "online").await;
    let mut ms = Vec::new();
    for round in 0..10 {
        let pressed = Instant::now();
        let (code, r) = call(b, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
        assert_eq!((code, r["delivered"].as_bool()), (200, Some(true)), "round {round}: {r}");
        let got = next_where(&mut agent, Duration::from_secs(5), |v| v["type"] == "estop").await;
        assert!(got.is_some(), "round {round}: the agent on A got no e-stop from B");
        ms.push(pressed.elapsed().as_secs_f64() * 1e3);
        let (code, _) = call(b, "POST", &format!("/api/v1/robots/{robot}/release"), None).await;
        assert_eq!(code, 200);
        assert!(next_where(&mut agent, Duration::from_secs(5), |v| v["type"] == "release").await.is_some(), "round {round}: no release");
    }
    ms.sort_by(f64::total_cmp);
    eprintln!("e-stop latency, REST on replica B to the message at an agent on replica A, 10 presses: median {:.1} ms, max {:.1} ms", ms[5], ms[9]);
    // A relay rides on NOTIFY; the 2 s sweep is only the fallback.
    assert!(ms[5] < 500.0, "median {:.1} ms: the e-stop waited for the sweep, not the notification", ms[5]);

    // The robot moves to B: A's session is closed as replaced, and B holds it.
    let mut moved = socket(b, "/api/v1/agent", &token).await;
    moved.send(Message::Text(hello.to_string().into())).await.unwrap();
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(m) = agent.next().await {
            match m {
                Ok(Message::Close(f)) => return f.map(|f| f.reason.to_string()),
                Err(_) => return None,
                _ => {}
            }
        }
        None
    })
    .await;
    assert!(matches!(&closed, Ok(Some(r)) if r.contains("replaced")), "{closed:?}");
    let (code, r) = call(a, "POST", &format!("/api/v1/robots/{robot}/estop"), None).await;
    assert_eq!((code, r["delivered"].as_bool()), (200, Some(true)), "{r}");
    assert!(next_where(&mut moved, Duration::from_secs(5), |v| v["type"] == "estop").await.is_some(), "the e-stop on A did not reach the agent now on B");
}

/// A replica sends its live events through PostgreSQL only while another
/// one has dashboards watching: none once its start's grace is over and
/// nobody watches elsewhere, and again as soon as a dashboard connects to
/// another replica, whose socket then gets the events.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: scripts/test.sh runs it with AROS_TEST_POSTGRES"]
async fn live_events_cross_replicas_only_while_a_dashboard_watches_elsewhere() {
    let _ = postgres();
    let dir = temp_dir("replicas-watch");
    let db = dir.join("aros.db");
    let (a, b) = (free_port(), free_port());
    let _ra = server(&db, a, 1, 25.0);
    let _rb = server_with(&db, b, 1.0, &[]);
    let started = Instant::now();
    let robots = wait_for(b, "/api/v1/robots", Duration::from_secs(30), |v| v[0]["link"] == "online").await;
    let robot = robots[0]["id"].as_i64().unwrap();
    // What crosses: the test listens to the live channel itself.
    let mut listener = sqlx::postgres::PgListener::connect(&database(&db)).await.unwrap();
    listener.listen("aros_live").await.unwrap();
    // Past the start's grace (publishing until it knows who watches).
    tokio::time::sleep((aros_server::store::replicas::WATCH_TTL + Duration::from_secs(1)).saturating_sub(started.elapsed())).await;
    let _ = notes(&mut listener, Duration::from_millis(200)).await;
    let idle = notes(&mut listener, Duration::from_secs(2)).await;
    assert_eq!(idle, 0, "{idle} live notifications in 2 s with no dashboard open on any replica");
    // A dashboard on B: A's robot's statuses cross again, at once.
    let mut live = socket(b, "/api/v1/live", TOKEN).await;
    let t0 = Instant::now();
    let status = next_where(&mut live, Duration::from_secs(5), |v| v["type"] == "status" && v["robot_id"] == robot).await;
    assert!(status.is_some(), "B's live socket saw no status of the robot on A within 5 s");
    eprintln!("first status across replicas {:.0} ms after the dashboard connected", t0.elapsed().as_secs_f64() * 1e3);
    assert!(notes(&mut listener, Duration::from_secs(1)).await > 0, "no live notification while a dashboard watches on B");
}

/// The notifications `listener` receives within `within`.
async fn notes(listener: &mut sqlx::postgres::PgListener, within: Duration) -> usize {
    let mut n = 0;
    let deadline = Instant::now() + within;
    while let Ok(Ok(Some(_))) = tokio::time::timeout(deadline.saturating_duration_since(Instant::now()), listener.try_recv()).await {
        n += 1;
    }
    n
}
