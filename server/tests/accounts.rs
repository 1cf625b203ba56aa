//! Operator accounts as a lab uses them, against an in-process
//! `aros-server` on loopback: the admin signs in with a password and gets
//! a hardened cookie, adds a viewer and an operator, each can do what the
//! role allows and is told why not otherwise, every safety action lands in
//! the audit log with who did it, the live stream takes the cookie, and
//! signing out ends both the cookie and the stream. Traffic goes only to
//! 127.0.0.1; every wait is bounded.

use aros_server::{build_app, Config};
use futures_util::StreamExt;
use serde_json::{json, Value};
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const ADMIN_PASSWORD: &str = "orchard-admin-2026";

struct Server {
    port: u16,
    _dir: tempfile::TempDir,
}

async fn start() -> Server {
    start_in(tempfile::Builder::new().prefix("aros-accounts-").tempdir().unwrap(), ADMIN_PASSWORD).await
}

/// The service's configuration on the database in `dir`, `admin`'s password set to `password`.
fn config_in(dir: &std::path::Path, password: &str) -> Config {
    Config {
        db: dir.join("aros.db").to_string_lossy().into(),
        listen: "127.0.0.1:0".into(),
        admin_token: Some("aros_op_accounts".into()),
        admin_password: Some(password.into()),
        demo: false,
        demo_robots: 0,
        time_scale: 1.0,
        max_connections: 64,
        web_dir: Some(dir.join("none")),
        log_format: Default::default(),
        tls_cert: None,
        tls_key: None,
        metrics_listen: None,
    }
}

/// The service on the database in `dir`, `admin`'s password set to `password`.
async fn start_in(dir: tempfile::TempDir, password: &str) -> Server {
    let (app, created, state) = build_app(&config_in(dir.path(), password)).await.unwrap();
    assert!(created.admin_password.is_none() && created.admin_token.is_none(), "both were given");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(aros_server::http::listener::serve(listener, app, Default::default(), Some(state.link_runtime.clone()), std::future::pending()));
    Server { port, _dir: dir }
}

/// A response: status, headers, JSON body.
struct Res {
    code: u16,
    headers: reqwest::header::HeaderMap,
    body: Value,
}

impl Server {
    /// A call with the admin API token (no cookie, so no CSRF rule).
    async fn token(&self, method: &str, path: &str, body: Option<Value>) -> Res {
        self.req(method, path, None, body, &[("Authorization", "Bearer aros_op_accounts")]).await
    }

    async fn req(&self, method: &str, path: &str, cookie: Option<&str>, body: Option<Value>, extra: &[(&str, &str)]) -> Res {
        let mut r = reqwest::Client::new().request(method.parse().unwrap(), format!("http://127.0.0.1:{}{path}", self.port)).timeout(Duration::from_secs(30));
        if let Some(c) = cookie {
            r = r.header("Cookie", c);
            // As the dashboard's browser sends it (CSRF: the service's own origin).
            if !extra.iter().any(|(k, _)| k.eq_ignore_ascii_case("origin")) {
                r = r.header("Origin", format!("http://127.0.0.1:{}", self.port));
            }
            if body.is_none() && method != "GET" {
                r = r.header("Content-Type", "application/json");
            }
        }
        for (k, v) in extra {
            r = r.header(*k, *v);
        }
        if let Some(b) = body {
            r = r.json(&b);
        }
        let resp = r.send().await.unwrap();
        let (code, headers) = (resp.status().as_u16(), resp.headers().clone());
        let text = resp.text().await.unwrap();
        Res { code, headers, body: serde_json::from_str(&text).unwrap_or(Value::String(text)) }
    }

    /// Signs in; returns the `Cookie` header value and the `Set-Cookie` text.
    async fn sign_in(&self, name: &str, password: &str) -> (String, String) {
        let r = self.req("POST", "/api/v1/session", None, Some(json!({"name": name, "password": password})), &[]).await;
        assert_eq!(r.code, 200, "{}", r.body);
        let set = r.headers.get("set-cookie").expect("a session cookie").to_str().unwrap().to_string();
        (set.split(';').next().unwrap().to_string(), set)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roles_cookies_audit_and_sign_out() {
    let s = start().await;
    // Wrong password and unknown name: the same answer, naming neither.
    for (name, pw) in [("admin", "not-the-password"), ("nobody", ADMIN_PASSWORD)] {
        let r = s.req("POST", "/api/v1/session", None, Some(json!({"name": name, "password": pw})), &[]).await;
        assert_eq!((r.code, r.body["message"].as_str()), (401, Some("wrong name or password")), "{}", r.body);
        assert!(r.headers.get("set-cookie").is_none());
    }
    let r = s.req("GET", "/api/v1/robots", None, None, &[]).await;
    assert_eq!(r.code, 401, "nothing without a session");

    let (admin, set) = s.sign_in("admin", ADMIN_PASSWORD).await;
    for attr in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(set.contains(attr), "{attr} in {set}");
    }
    assert!(!set.contains("Secure"), "plain HTTP: no Secure flag ({set})");
    let tls = s.req("POST", "/api/v1/session", None, Some(json!({"name": "admin", "password": ADMIN_PASSWORD})), &[("X-Forwarded-Proto", "https")]).await;
    assert!(tls.headers.get("set-cookie").unwrap().to_str().unwrap().contains("; Secure"), "behind a TLS proxy the cookie is Secure");
    let me = s.req("GET", "/api/v1/session", Some(&admin), None, &[]).await;
    assert_eq!((me.body["name"].as_str(), me.body["role"].as_str()), (Some("admin"), Some("admin")), "{}", me.body);

    // Accounts: a viewer and an operator; bad input names its field.
    let bad = s.req("POST", "/api/v1/operators", Some(&admin), Some(json!({"name": "vera", "role": "viewer", "password": "short"})), &[]).await;
    assert_eq!((bad.code, bad.body["field"].as_str()), (422, Some("password")), "{}", bad.body);
    let bad = s.req("POST", "/api/v1/operators", Some(&admin), Some(json!({"name": "vera", "role": "boss", "password": "long enough"})), &[]).await;
    assert_eq!(bad.code, 422, "an unknown role is refused: {}", bad.body);
    for (name, role) in [("vera", "viewer"), ("otto", "operator")] {
        let r = s.req("POST", "/api/v1/operators", Some(&admin), Some(json!({"name": name, "role": role, "password": format!("{name}-password")})), &[]).await;
        assert_eq!(r.code, 201, "{}", r.body);
        assert!(r.body.get("password_hash").is_none() && r.body.get("password").is_none());
    }
    let dup = s.req("POST", "/api/v1/operators", Some(&admin), Some(json!({"name": "vera", "role": "viewer", "password": "another-one"})), &[]).await;
    assert_eq!(dup.code, 409);
    let (vera, _) = s.sign_in("vera", "vera-password").await;
    let (otto, _) = s.sign_in("otto", "otto-password").await;

    // A robot to act on.
    let r = s.req("POST", "/api/v1/robots", Some(&admin), Some(json!({"name": "row-7"})), &[]).await;
    assert_eq!(r.code, 201, "{}", r.body);
    let robot = r.body["id"].as_i64().unwrap();

    // The viewer reads and may press the e-stop, but not release or start.
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&vera), None, &[]).await.code, 200);
    assert_eq!(s.req("POST", "/api/v1/estop", Some(&vera), None, &[]).await.code, 200, "anyone signed in may stop the fleet");
    let r = s.req("POST", "/api/v1/release", Some(&vera), None, &[]).await;
    assert_eq!(r.code, 403);
    assert!(r.body["message"].as_str().unwrap().contains("vera is signed in as viewer; this needs the operator role"), "{}", r.body);
    let r = s.req("POST", "/api/v1/trials", Some(&vera), Some(json!({"robot_id": robot, "path_id": 1, "controller": "pd"})), &[]).await;
    assert_eq!(r.code, 403, "{}", r.body);
    assert_eq!(s.req("GET", "/api/v1/operators", Some(&otto), None, &[]).await.code, 403, "accounts are the admin's");
    // The operator releases the whole fleet at once.
    let r = s.req("POST", "/api/v1/release", Some(&otto), None, &[]).await;
    assert_eq!((r.code, r.body["released"].clone()), (200, json!([robot])), "{}", r.body);

    // The audit log names who did each.
    let log = s.req("GET", "/api/v1/audit", Some(&vera), None, &[]).await.body;
    let entries: Vec<(String, String)> =
        log.as_array().unwrap().iter().map(|e| (e["actor"].as_str().unwrap().to_string(), e["action"].as_str().unwrap().to_string())).collect();
    for want in [("vera", "estop_fleet"), ("otto", "release_fleet"), ("admin", "operator_create"), ("admin", "robot_register"), ("vera", "sign_in")] {
        assert!(entries.iter().any(|(a, b)| a == want.0 && b == want.1), "{want:?} in {entries:?}");
    }
    assert!(!entries.iter().any(|(_, b)| b == "release"), "the refused release is not logged as done");

    // The last admin stays an admin.
    let ops = s.req("GET", "/api/v1/operators", Some(&admin), None, &[]).await.body;
    let admin_id = ops.as_array().unwrap().iter().find(|o| o["name"] == "admin").unwrap()["id"].as_i64().unwrap();
    assert_eq!(s.req("PATCH", &format!("/api/v1/operators/{admin_id}"), Some(&admin), Some(json!({"role": "viewer"})), &[]).await.code, 409);
    assert_eq!(s.req("DELETE", &format!("/api/v1/operators/{admin_id}"), Some(&admin), None, &[]).await.code, 409);

    // The live stream takes the cookie, and ends when its session does.
    let mut req = format!("ws://127.0.0.1:{}/api/v1/live", s.port).into_client_request().unwrap();
    req.headers_mut().insert("cookie", otto.parse().unwrap());
    let (mut live, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    assert_eq!(s.req("POST", &format!("/api/v1/robots/{robot}/estop"), Some(&otto), None, &[]).await.code, 200);
    let got = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = live.next().await {
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "estop" {
                    return Some(v);
                }
            }
        }
        None
    })
    .await
    .expect("the e-stop event arrives");
    assert_eq!(got.unwrap()["robot_id"], json!(robot));
    let out = s.req("DELETE", "/api/v1/session", Some(&otto), None, &[]).await;
    assert_eq!(out.code, 204);
    assert!(out.headers.get("set-cookie").unwrap().to_str().unwrap().contains("Max-Age=0"), "the cookie is cleared");
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&otto), None, &[]).await.code, 401, "a signed-out session is refused");
    let ended = tokio::time::timeout(Duration::from_secs(15), async {
        while let Some(Ok(m)) = live.next().await {
            if let Message::Close(f) = m {
                return f.map(|f| u16::from(f.code));
            }
        }
        None
    })
    .await
    .expect("the signed-out session's stream ends within the check interval");
    assert_eq!(ended, Some(4001));
    // A password change ends the account's other sessions.
    let ops = s.req("GET", "/api/v1/operators", Some(&admin), None, &[]).await.body;
    let vera_id = ops.as_array().unwrap().iter().find(|o| o["name"] == "vera").unwrap()["id"].as_i64().unwrap();
    assert_eq!(s.req("PATCH", &format!("/api/v1/operators/{vera_id}"), Some(&admin), Some(json!({"password": "a new password"})), &[]).await.code, 200);
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&vera), None, &[]).await.code, 401);
}

/// The audit log's (actor, action, detail) entries, newest first.
async fn audit(s: &Server) -> Vec<(String, String, String)> {
    let log = s.token("GET", "/api/v1/audit", None).await.body;
    log.as_array()
        .unwrap()
        .iter()
        .map(|e| (e["actor"].as_str().unwrap_or("").to_string(), e["action"].as_str().unwrap().to_string(), e["detail"].as_str().unwrap_or("").to_string()))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_on_another_origin_cannot_act_with_the_cookie() {
    let s = start().await;
    let robot = s.token("POST", "/api/v1/robots", Some(json!({"name": "r1"}))).await.body["id"].as_i64().unwrap();
    assert_eq!(s.token("POST", "/api/v1/estop", None).await.code, 200);
    let (admin, _) = s.sign_in("admin", ADMIN_PASSWORD).await;
    let latched = || async { s.token("GET", &format!("/api/v1/robots/{robot}"), None).await.body["estop"] == json!(true) };
    // Another port of the same host (same site, so SameSite=Strict sends
    // the cookie): refused, whatever the content type, and nothing released.
    for (origin, ctype) in
        [("http://127.0.0.1:19999", "application/json"), ("http://127.0.0.1:19999", "application/x-www-form-urlencoded"), ("null", "text/plain")]
    {
        let r = s.req("POST", "/api/v1/release", Some(&admin), None, &[("Origin", origin), ("Content-Type", ctype)]).await;
        assert_eq!(r.code, 403, "{origin} {ctype}: {}", r.body);
        assert!(r.body["message"].as_str().unwrap().contains("cross-origin"), "{}", r.body);
        assert!(latched().await, "still latched after a forged release from {origin}");
    }
    // A browser that sends no Origin but says the request is cross-site.
    let r = s.req("POST", "/api/v1/release", Some(&admin), None, &[("Origin", ""), ("Sec-Fetch-Site", "same-site")]).await;
    assert_eq!(r.code, 403, "{}", r.body);
    // Its own origin but a form's content type (what a form can send).
    let own = format!("http://127.0.0.1:{}", s.port);
    let r = s.req("POST", "/api/v1/release", Some(&admin), Some(json!({})), &[("Origin", &own), ("Content-Type", "application/x-www-form-urlencoded")]).await;
    assert_eq!(r.code, 403, "{}", r.body);
    assert!(latched().await);
    // The dashboard's own request goes through.
    assert_eq!(s.req("POST", "/api/v1/release", Some(&admin), None, &[]).await.code, 200);
    assert!(!latched().await);
    assert!(audit(&s).await.iter().any(|(a, b, _)| a == "admin" && b == "release_fleet"), "the one release that went through is audited");
    // The live socket refuses another origin's page, and takes its own.
    let mut req = format!("ws://127.0.0.1:{}/api/v1/live", s.port).into_client_request().unwrap();
    req.headers_mut().insert("cookie", admin.parse().unwrap());
    req.headers_mut().insert("origin", "http://127.0.0.1:19999".parse().unwrap());
    assert!(tokio_tungstenite::connect_async(req).await.is_err(), "another origin's live socket is refused");
    let mut req = format!("ws://127.0.0.1:{}/api/v1/live", s.port).into_client_request().unwrap();
    req.headers_mut().insert("cookie", admin.parse().unwrap());
    req.headers_mut().insert("origin", own.parse().unwrap());
    assert!(tokio_tungstenite::connect_async(req).await.is_ok());
    // Scripts with a token are not affected.
    assert_eq!(s.req("POST", "/api/v1/estop", None, None, &[("Authorization", "Bearer aros_op_accounts"), ("Origin", "http://evil.test")]).await.code, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn failed_sign_ins_are_audited_and_slowed() {
    let s = start().await;
    let wrong = json!({"name": "admin", "password": "not the password"});
    for _ in 0..4 {
        let r = s.req("POST", "/api/v1/session", None, Some(wrong.clone()), &[]).await;
        assert_eq!(r.code, 401, "{}", r.body);
    }
    // The fourth failure set a delay: even the right password waits it out.
    let r = s.req("POST", "/api/v1/session", None, Some(json!({"name": "admin", "password": ADMIN_PASSWORD})), &[]).await;
    assert_eq!(r.code, 429, "{}", r.body);
    let retry: u64 = r.headers.get("retry-after").expect("Retry-After").to_str().unwrap().parse().unwrap();
    assert!((1..=2).contains(&retry), "retry after {retry}");
    assert!(r.body["message"].as_str().unwrap().contains("account admin"), "{}", r.body);
    tokio::time::sleep(Duration::from_millis(retry * 1000 + 100)).await;
    s.sign_in("admin", ADMIN_PASSWORD).await;
    let log = audit(&s).await;
    let failed: Vec<_> = log.iter().filter(|(a, b, _)| a == "admin" && b == "sign_in_failed").collect();
    assert_eq!(failed.len(), 4, "every failure is audited: {log:?}");
    assert!(failed[0].2.contains("127.0.0.1"), "with its address: {failed:?}");
    // A success cleared the record: the next wrong password is a plain 401.
    assert_eq!(s.req("POST", "/api/v1/session", None, Some(wrong), &[]).await.code, 401);
    // Sign-in from a page on another origin is refused (login CSRF).
    let r = s.req("POST", "/api/v1/session", None, Some(json!({"name": "admin", "password": ADMIN_PASSWORD})), &[("Origin", "http://127.0.0.1:19999")]).await;
    assert_eq!(r.code, 403, "{}", r.body);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_change_applies_nothing_and_no_race_removes_the_last_admin() {
    let s = &start().await;
    let make = |name: &'static str, role: &'static str| async move {
        let r = s.token("POST", "/api/v1/operators", Some(json!({"name": name, "role": role, "password": "long enough pw"}))).await;
        assert_eq!(r.code, 201, "{}", r.body);
        r.body["id"].as_i64().unwrap()
    };
    let otto = make("otto", "operator").await;
    let (cookie, _) = s.sign_in("otto", "long enough pw").await;
    // A valid role with an invalid password: 422, and nothing changed.
    let r = s.token("PATCH", &format!("/api/v1/operators/{otto}"), Some(json!({"role": "admin", "password": "x"}))).await;
    assert_eq!(r.code, 422, "{}", r.body);
    let ops = s.token("GET", "/api/v1/operators", None).await.body;
    assert_eq!(ops.as_array().unwrap().iter().find(|o| o["id"] == otto).unwrap()["role"], "operator", "the role is not applied");
    assert!(!audit(s).await.iter().any(|(_, b, _)| b == "operator_update"), "no entry for a refused change");
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&cookie), None, &[]).await.code, 200, "its sessions are kept");
    // A change that is applied has its entry.
    assert_eq!(s.token("PATCH", &format!("/api/v1/operators/{otto}"), Some(json!({"role": "viewer"}))).await.code, 200);
    assert!(audit(s).await.iter().any(|(_, b, d)| b == "operator_update" && d.contains("operator → viewer")));
    // Demoting or removing every admin at once leaves one, every round.
    let ops = s.token("GET", "/api/v1/operators", None).await.body;
    let mut admin = ops.as_array().unwrap().iter().find(|o| o["name"] == "admin").unwrap()["id"].as_i64().unwrap();
    for round in 0..6 {
        let a = make(["a0", "a1", "a2", "a3", "a4", "a5"][round], "admin").await;
        let b = make(["b0", "b1", "b2", "b3", "b4", "b5"][round], "admin").await;
        let ids = [admin, a, b];
        let demote = |id: i64, i: usize| async move {
            if (i + round).is_multiple_of(2) {
                s.token("PATCH", &format!("/api/v1/operators/{id}"), Some(json!({"role": "viewer"}))).await.code
            } else {
                s.token("DELETE", &format!("/api/v1/operators/{id}"), None).await.code
            }
        };
        let codes = futures_util::future::join_all(ids.iter().enumerate().map(|(i, id)| demote(*id, i))).await;
        let ops = s.token("GET", "/api/v1/operators", None).await.body;
        let admins: Vec<i64> = ops.as_array().unwrap().iter().filter(|o| o["role"] == "admin").map(|o| o["id"].as_i64().unwrap()).collect();
        assert_eq!(admins.len(), 1, "round {round}: codes {codes:?}, admins {admins:?}");
        assert_eq!(codes.iter().filter(|c| **c == 409).count(), 1, "round {round}: {codes:?}");
        // The survivor is the next round's first admin; the others go.
        admin = admins[0];
        for id in ids.into_iter().filter(|id| *id != admin) {
            let _ = s.token("DELETE", &format!("/api/v1/operators/{id}"), None).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_admin_password_ends_the_old_sessions() {
    let dir = tempfile::Builder::new().prefix("aros-accounts-").tempdir().unwrap();
    let path = dir.path().to_path_buf();
    let s = start_in(dir, ADMIN_PASSWORD).await;
    let (cookie, _) = s.sign_in("admin", ADMIN_PASSWORD).await;
    // The same password at the next start keeps the session.
    let _ = build_app(&config_in(&path, ADMIN_PASSWORD)).await.unwrap();
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&cookie), None, &[]).await.code, 200, "an unchanged password keeps the session");
    let _ = build_app(&config_in(&path, "a rotated admin password")).await.unwrap();
    assert_eq!(s.req("GET", "/api/v1/robots", Some(&cookie), None, &[]).await.code, 401, "a rotated password ends it");
    s.sign_in("admin", "a rotated admin password").await;
}
