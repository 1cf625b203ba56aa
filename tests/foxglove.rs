//! Foxglove live (`/api/v1/foxglove`), tried with a client written from
//! Foxglove's WebSocket protocol specification (`foxglove.websocket.v1`):
//! the handshake's subprotocol, `serverInfo` and `advertise`, `subscribe`,
//! binary Message Data frames (opcode 1, subscription id, receive time,
//! payload) decoded by each channel's encoding, and `unsubscribe`; and the
//! refusals: no credential, a wrong, robot or used ticket, no subprotocol,
//! no robot, an unknown robot.

mod common;

use aros_agent::ros2_msgs::{from_cdr, Odometry, TrackingError};
use common::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Opens the socket with `query`, the subprotocol offered unless `bare`,
/// and `bearer` as the Authorization header: the socket, or the HTTP
/// status and body it was refused with.
async fn connect(port: u16, query: &str, bearer: Option<&str>, bare: bool) -> Result<Socket, (u16, String)> {
    let mut req = format!("ws://127.0.0.1:{port}/api/v1/foxglove{query}").into_client_request().unwrap();
    if !bare {
        req.headers_mut().insert("sec-websocket-protocol", "foxglove.websocket.v1".parse().unwrap());
    }
    if let Some(t) = bearer {
        req.headers_mut().insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((ws, resp)) => {
            assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.websocket.v1", "the server selects the subprotocol");
            Ok(ws)
        }
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            let body = r.body().as_ref().map(|b| String::from_utf8_lossy(b).into_owned()).unwrap_or_default();
            Err((r.status().as_u16(), body))
        }
        Err(e) => panic!("connect: {e}"),
    }
}

/// The next JSON (text) message.
async fn next_json(ws: &mut Socket) -> Value {
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await.expect("a message within 10 s").unwrap().unwrap() {
            Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            Message::Binary(_) => continue,
            _ => continue,
        }
    }
}

/// A Message Data frame: subscription id, receive time [ns], payload.
fn message_data(b: &[u8]) -> (u32, u64, &[u8]) {
    assert_eq!(b[0], 0x01, "opcode 1, Message Data");
    (u32::from_le_bytes(b[1..5].try_into().unwrap()), u64::from_le_bytes(b[5..13].try_into().unwrap()), &b[13..])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_subscribes_decodes_live_messages_and_unsubscribes() {
    let dir = temp_dir("foxglove");
    let port = free_port();
    let _server = server(&dir.join("aros.db"), port, 1, 10.0);
    let robots = wait_for(port, "/api/v1/robots", Duration::from_secs(30), |v| v[0]["link"] == "online").await;
    let robot = robots[0]["id"].as_i64().unwrap();

    // Refusals, each naming what is wrong.
    let (code, body) = connect(port, &format!("?robot_id={robot}"), None, false).await.err().unwrap();
    assert!(code == 401 && body.contains("ticket"), "{code} {body}");
    let (code, body) = connect(port, &format!("?robot_id={robot}&ticket=fgt_made_up"), None, false).await.err().unwrap();
    assert!(code == 401 && body.contains("not a ticket"), "{code} {body}");
    let (code, body) = connect(port, "", Some(TOKEN), false).await.err().unwrap();
    assert!(code == 400 && body.contains("robot_id"), "{code} {body}");
    let (code, body) = connect(port, "?robot_id=999", Some(TOKEN), false).await.err().unwrap();
    assert_eq!(code, 404, "{body}");
    let (code, body) = connect(port, &format!("?robot_id={robot}"), Some(TOKEN), true).await.err().unwrap();
    assert!(code == 400 && body.contains("foxglove.websocket.v1"), "{code} {body}");
    let (code, body) = connect(port, &format!("?robot_id={robot}"), Some("aros_op_wrong"), false).await.err().unwrap();
    assert_eq!(code, 401, "{body}");

    // A ticket: minted with the token, used once, in the URL alone.
    let (code, t) = call(port, "POST", "/api/v1/foxglove/tickets", Some(json!({"robot_id": robot}))).await;
    assert_eq!(code, 201, "{t}");
    let url = t["url"].as_str().unwrap().strip_prefix("/api/v1/foxglove").unwrap().to_string();
    assert!(url.contains(&format!("robot_id={robot}")) && !url.contains(TOKEN), "{url}");
    let left = t["expires_at"].as_f64().unwrap() - std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    assert!((55.0..=61.0).contains(&left), "expires in {left} s");
    let mut by_ticket = connect(port, &url, None, false).await.expect("the ticket opens the socket");
    assert_eq!(next_json(&mut by_ticket).await["op"], "serverInfo");
    let (code, body) = connect(port, &url, None, false).await.err().unwrap();
    assert!(code == 401 && body.contains("used already"), "a ticket is single-use: {code} {body}");
    drop(by_ticket);

    // The client from the specification, by the Bearer header.
    let mut ws = connect(port, &format!("?robot_id={robot}"), Some(TOKEN), false).await.unwrap();
    let info = next_json(&mut ws).await;
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert_eq!(info["metadata"]["robot_id"], robot.to_string());
    let adv = next_json(&mut ws).await;
    assert_eq!(adv["op"], "advertise", "{adv}");
    let channels: HashMap<String, Value> = adv["channels"].as_array().unwrap().iter().map(|c| (c["topic"].as_str().unwrap().to_string(), c.clone())).collect();
    for (topic, encoding, schema_name) in [
        ("/aros/odometry", "cdr", "nav_msgs/msg/Odometry"),
        ("/tf", "cdr", "tf2_msgs/msg/TFMessage"),
        ("/cmd_vel", "cdr", "geometry_msgs/msg/Twist"),
        ("/aros/tracking_error", "cdr", "aros_msgs/msg/TrackingError"),
        ("/aros/location", "json", "foxglove.LocationFix"),
        ("/aros/scene", "json", "foxglove.SceneUpdate"),
        ("/aros/log", "json", "foxglove.Log"),
    ] {
        let c = &channels[topic];
        assert_eq!((c["encoding"].as_str(), c["schemaName"].as_str()), (Some(encoding), Some(schema_name)), "{c}");
        let schema = c["schema"].as_str().unwrap();
        match encoding {
            // A ros2msg schema: the definition, then its dependencies.
            "cdr" => assert!(c["schemaEncoding"] == "ros2msg" && schema.contains("std_msgs/Header header") || topic == "/cmd_vel", "{topic}: {schema}"),
            _ => assert!(c["schemaEncoding"] == "jsonschema" && serde_json::from_str::<Value>(schema).is_ok(), "{topic}"),
        }
    }
    let id_of = |topic: &str| channels[topic]["id"].as_u64().unwrap();
    let subs = json!({"op": "subscribe", "subscriptions": [
        {"id": 10, "channelId": id_of("/aros/odometry")},
        {"id": 11, "channelId": id_of("/aros/tracking_error")},
        {"id": 12, "channelId": id_of("/aros/scene")},
        {"id": 13, "channelId": id_of("/aros/log")},
        {"id": 14, "channelId": id_of("/aros/location")},
    ]});
    ws.send(Message::Text(subs.to_string().into())).await.unwrap();
    // A subscription id may not be reused: a warning status, nothing else.
    ws.send(Message::Text(json!({"op": "subscribe", "subscriptions": [{"id": 10, "channelId": id_of("/cmd_vel")}]}).to_string().into())).await.unwrap();

    let (_, paths) = call(port, "GET", "/api/v1/paths", None).await;
    let short = paths.as_array().unwrap().iter().find(|p| p["name"].as_str().unwrap().contains("short")).unwrap()["id"].clone();
    let t = start_when_ready(port, json!({"robot_id": robot, "path_id": short, "controller": "pd"})).await;
    let trial = t["id"].as_i64().unwrap();

    let mut got: HashMap<u32, usize> = HashMap::new();
    let (mut scene, mut warned, mut last_odom) = (None::<Value>, false, None::<Odometry>);
    let deadline = Instant::now() + Duration::from_secs(60);
    while got.get(&10).copied().unwrap_or(0) < 100 || got.get(&11).copied().unwrap_or(0) < 100 || scene.is_none() {
        assert!(Instant::now() < deadline, "live messages within 60 s: {got:?}, scene {}", scene.is_some());
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await.unwrap().unwrap().unwrap() {
            Message::Binary(b) => {
                let (sub, at_ns, payload) = message_data(&b);
                assert!(at_ns > 1_700_000_000_000_000_000, "a receive time in ns: {at_ns}");
                *got.entry(sub).or_default() += 1;
                match sub {
                    10 => {
                        let o: Odometry = from_cdr(payload).unwrap();
                        assert_eq!((o.header.frame_id.as_str(), o.child_frame_id.as_str()), ("map", "base_link"));
                        last_odom = Some(o);
                    }
                    11 => {
                        let e: TrackingError = from_cdr(payload).unwrap();
                        assert!(e.x_e.is_finite() && e.y_e.abs() < 1.0 && !e.segment.is_empty(), "{e:?}");
                    }
                    12 => scene = Some(serde_json::from_slice(payload).unwrap()),
                    13 | 14 => {
                        serde_json::from_slice::<Value>(payload).unwrap();
                    }
                    other => panic!("a frame for subscription {other}, never made"),
                }
            }
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                assert_eq!(v["op"], "status", "{v}");
                warned |= v["message"].as_str().unwrap().contains("in use");
            }
            _ => {}
        }
    }
    assert!(warned, "a reused subscription id is answered by a status");
    let scene = scene.unwrap();
    let entities = scene["entities"].as_array().unwrap();
    assert!(entities.iter().any(|e| e["cylinders"].as_array().is_some_and(|c| c.len() > 10)), "the trees");
    assert!(entities.iter().any(|e| e["lines"][0]["points"].as_array().is_some_and(|p| p.len() > 10)), "the path");
    let o = last_odom.unwrap();
    let (_, tr) = call(port, "GET", &format!("/api/v1/trials/{trial}"), None).await;
    assert!(tr["status"] == "running" || tr["status"] == "completed", "{tr}");
    assert!(o.pose.pose.position.x.is_finite());

    // Unsubscribe: after a moment for frames in flight, no more odometry.
    ws.send(Message::Text(json!({"op": "unsubscribe", "subscriptionIds": [10]}).to_string().into())).await.unwrap();
    let settle = Instant::now() + Duration::from_millis(500);
    let (mut after, mut others) = (0, 0);
    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        if let Ok(Some(Ok(Message::Binary(b)))) = tokio::time::timeout(Duration::from_millis(200), ws.next()).await {
            let (sub, _, _) = message_data(&b);
            if Instant::now() > settle {
                if sub == 10 {
                    after += 1;
                } else {
                    others += 1;
                }
            }
        }
    }
    assert_eq!(after, 0, "odometry after unsubscribing");
    assert!(others > 0 || tr["status"] == "completed", "the other subscriptions go on");
    let _ = ws.close(None).await;
}
