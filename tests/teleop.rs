//! Teleoperation end to end on a simulated robot: a real aros-server with
//! one demo agent, two operators' live sockets. One driver at a time, by a
//! lease others see and an admin can break; twists drive the robot within
//! the caps; the deadman, the e-stop and a closed dashboard stop it; no
//! trial while it is driven; every take, release and break audited.

mod common;

use common::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A request as a signed-in operator's dashboard sends it: its session
/// cookie and the dashboard's origin.
async fn call_as(port: u16, cookie: &str, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let mut r = reqwest::Client::new()
        .request(method.parse().unwrap(), format!("http://127.0.0.1:{port}{path}"))
        .header("cookie", cookie)
        .header("origin", format!("http://127.0.0.1:{port}"))
        .header("content-type", "application/json");
    if let Some(b) = body {
        r = r.json(&b);
    }
    let resp = r.send().await.unwrap();
    let code = resp.status().as_u16();
    let text = resp.text().await.unwrap();
    (code, serde_json::from_str(&text).unwrap_or(Value::String(text)))
}

/// An operator account, signed in: its session cookie.
async fn operator(port: u16, name: &str) -> String {
    let password = format!("{name}-password-1");
    let (code, o) = call(port, "POST", "/api/v1/operators", Some(json!({"name": name, "role": "operator", "password": password}))).await;
    assert_eq!(code, 201, "{o}");
    let resp =
        reqwest::Client::new().post(format!("http://127.0.0.1:{port}/api/v1/session")).json(&json!({"name": name, "password": password})).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let set = resp.headers().get("set-cookie").unwrap().to_str().unwrap();
    set.split(';').next().unwrap().to_string()
}

async fn live(port: u16, cookie: &str) -> Socket {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://127.0.0.1:{port}/api/v1/live").into_client_request().unwrap();
    req.headers_mut().insert("cookie", cookie.parse().unwrap());
    req.headers_mut().insert("origin", format!("http://127.0.0.1:{port}").parse().unwrap());
    tokio_tungstenite::connect_async(req).await.unwrap().0
}

async fn twist(ws: &mut Socket, robot: i64, v: f64, omega: f64) {
    ws.send(Message::Text(json!({"type": "teleop", "robot_id": robot, "v": v, "omega": omega}).to_string().into())).await.unwrap();
}

/// Sends `(v, ω)` at 20 Hz for `secs`, answering nothing.
async fn drive(ws: &mut Socket, robot: i64, v: f64, omega: f64, secs: f64) {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        twist(ws, robot, v, omega).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The next event of `kind` on `ws`, within `within`.
async fn next_event(ws: &mut Socket, kind: &str, within: Duration) -> Option<Value> {
    tokio::time::timeout(within, async {
        while let Some(Ok(m)) = ws.next().await {
            if let Ok(text) = m.to_text() {
                let v: Value = serde_json::from_str(text).unwrap_or(Value::Null);
                if v["type"] == kind {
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

async fn status(port: u16) -> Value {
    call(port, "GET", "/api/v1/robots/1", None).await.1
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_driver_at_a_time_within_the_caps_and_every_stop_stops() {
    let dir = temp_dir("teleop");
    let port = free_port();
    let _s = server(&dir.join("aros.db"), port, 1, 1.0);
    // demo-1 is parked at the default path's start; once localized it can be driven.
    wait_for(port, "/api/v1/robots/1", Duration::from_secs(60), |v| {
        v["link"] == "online" && v["status"]["sensing"]["sigma_xy_m"].as_f64().is_some_and(|s| s < 0.2)
    })
    .await;
    let vera = operator(port, "vera").await;
    let otto = operator(port, "otto").await;

    // vera takes the lease; otto is refused, and sees who drives.
    let (code, lease) = call_as(port, &vera, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 200, "{lease}");
    assert_eq!(lease["driver"]["name"], "vera");
    assert_eq!((lease["max_v"].as_f64(), lease["max_omega"].as_f64()), (Some(0.6), Some(0.8)));
    let (code, refused) = call_as(port, &otto, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 409);
    assert!(refused["message"].as_str().unwrap().contains("driven by vera"), "{refused}");
    assert_eq!(status(port).await["driver"]["name"], "vera");
    let (code, _) = call_as(port, &vera, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 200, "taking one's own lease again is the same lease");

    // No trial while it is driven.
    let (code, t) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": 1, "path_id": 1, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 409, "{t}");
    assert!(t["message"].as_str().unwrap().contains("driven by vera"), "{t}");

    // vera drives 3 s at "full ahead" (2 m/s asked): the robot moves, at most 0.6 m/s.
    let mut ws = live(port, &vera).await;
    let before = status(port).await["status"].clone();
    let mut top = 0.0f64;
    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        twist(&mut ws, 1, 2.0, 0.0).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        let s = status(port).await;
        top = top.max(s["status"]["command"][0].as_f64().unwrap_or(0.0));
    }
    assert!(top > 0.3 && top <= 0.6 + 1e-9, "the command sent to the motors: {top} m/s");
    let after = status(port).await["status"].clone();
    let moved = (after["x"].as_f64().unwrap() - before["x"].as_f64().unwrap()).hypot(after["y"].as_f64().unwrap() - before["y"].as_f64().unwrap());
    assert!(moved > 0.5 && moved < 0.6 * 3.5, "moved {moved} m: {before} → {after}");
    assert_eq!(after["drive"]["alive"], true, "{after}");

    // otto's twists are refused, to him alone, naming the driver.
    let mut ws_otto = live(port, &otto).await;
    twist(&mut ws_otto, 1, 0.5, 0.0).await;
    let r = next_event(&mut ws_otto, "refused", Duration::from_secs(5)).await.expect("a refusal");
    assert!(r["message"].as_str().unwrap().contains("driven by vera"), "{r}");
    ws_otto.send(Message::Text("{\"type\": \"joystick\"}".into())).await.unwrap();
    let r = next_event(&mut ws_otto, "refused", Duration::from_secs(5)).await.expect("a refusal");
    assert!(r["message"].as_str().unwrap().contains("teleop"), "a malformed message is named: {r}");

    // The deadman: vera stops sending, the command is zero soon after.
    let t0 = Instant::now();
    wait_for(port, "/api/v1/robots/1", Duration::from_secs(3), |v| v["status"]["command"][0] == 0.0 && v["status"]["command"][1] == 0.0).await;
    assert!(t0.elapsed() < Duration::from_secs(2));

    // An e-stop during teleop zeroes the command while twists keep coming.
    drive(&mut ws, 1, 0.5, 0.3, 1.0).await;
    let (code, _) = call_as(port, &otto, "POST", "/api/v1/robots/1/estop", None).await;
    assert_eq!(code, 200);
    let end = Instant::now() + Duration::from_secs(2);
    let mut zeroed = false;
    while Instant::now() < end {
        twist(&mut ws, 1, 0.5, 0.3).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        let s = status(port).await["status"].clone();
        zeroed = s["command"] == json!([0.0, 0.0]) && s["estop"] == true;
        if zeroed && Instant::now() + Duration::from_millis(500) > end {
            break;
        }
    }
    assert!(zeroed, "the e-stop wins over the driver's twists: {}", status(port).await);
    let (code, _) = call_as(port, &vera, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 200, "the driver renews the lease while the robot is e-stopped");
    let (code, _) = call_as(port, &otto, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 409);
    let (code, _) = call(port, "POST", "/api/v1/robots/1/release", None).await;
    assert_eq!(code, 200);
    drive(&mut ws, 1, 0.4, 0.0, 1.0).await;
    assert!(status(port).await["status"]["command"][0].as_f64().unwrap() > 0.0, "released, the driver drives again");

    // vera's dashboard closes: the lease ends and the robot stops.
    drop(ws);
    wait_for(port, "/api/v1/robots/1", Duration::from_secs(5), |v| v["driver"].is_null() && v["status"]["command"][0] == 0.0).await;

    // otto takes it; vera (not an admin) cannot end it; the admin breaks it.
    let (code, _) = call_as(port, &otto, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 200);
    let (code, e) = call_as(port, &vera, "DELETE", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 403, "{e}");
    assert!(e["message"].as_str().unwrap().contains("otto"), "{e}");
    let (code, _) = call(port, "DELETE", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 204);
    assert!(status(port).await["driver"].is_null());
    // With the lease gone a trial may start again.
    let (code, t) = call(port, "POST", "/api/v1/trials", Some(json!({"robot_id": 1, "path_id": 1, "controller": "pd", "force": true}))).await;
    assert_eq!(code, 201, "{t}");
    let (code, e) = call_as(port, &vera, "POST", "/api/v1/robots/1/teleop", None).await;
    assert_eq!(code, 409, "nothing drives a robot while its trial runs: {e}");

    let (_, audit) = call(port, "GET", "/api/v1/audit", None).await;
    let actions: Vec<(String, String)> =
        audit.as_array().unwrap().iter().map(|e| (e["action"].as_str().unwrap().to_string(), e["actor"].as_str().unwrap_or("").to_string())).collect();
    for want in [("teleop_take", "vera"), ("teleop_release", "vera"), ("teleop_take", "otto"), ("teleop_break", "admin")] {
        assert!(actions.iter().any(|(a, who)| a == want.0 && who.contains(want.1)), "{want:?} in {actions:?}");
    }
}
