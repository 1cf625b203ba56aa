//! The link over TLS, with real processes on loopback: a test CA and the
//! server's certificate made here (rcgen), `aros-server --tls-cert
//! --tls-key`, and `aros-agent run --server https://… --ca …` with its
//! token in a file. A trial runs end to end; the server's certificate is
//! renewed under a connected agent and the link stays up; an agent that
//! trusts another CA is refused, with the host and the reason in its log;
//! an agent told to send its token in cleartext to another host refuses.

mod common;

use common::*;
use serde_json::{json, Value};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A CA and the certificates it signs.
struct Ca {
    cert: rcgen::Certificate,
    issuer: rcgen::Issuer<'static, rcgen::KeyPair>,
}

impl Ca {
    fn new(name: &str) -> Self {
        let mut params = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
        params.distinguished_name.push(rcgen::DnType::CommonName, name);
        params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
        params.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::DigitalSignature];
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = params.self_signed(&key).unwrap();
        let issuer = rcgen::Issuer::new(params, rcgen::KeyPair::from_pem(&key.serialize_pem()).unwrap());
        Self { cert, issuer }
    }

    /// A server certificate for `localhost` and 127.0.0.1: (cert PEM, key PEM).
    fn server(&self) -> (String, String) {
        let mut params = rcgen::CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap();
        params.distinguished_name.push(rcgen::DnType::CommonName, "aros test server");
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &self.issuer).unwrap();
        (cert.pem(), key.serialize_pem())
    }

    fn pem(&self) -> String {
        self.cert.pem()
    }
}

/// A client configuration that trusts `ca` only.
fn trusting(ca: &Ca) -> Arc<rustls::ClientConfig> {
    let mut roots = rustls::RootCertStore::empty();
    roots.add(ca.cert.der().clone()).unwrap();
    Arc::new(
        rustls::ClientConfig::builder_with_provider(aros_agent::agent::tls::provider())
            .with_safe_default_protocol_versions()
            .unwrap()
            .with_root_certificates(roots)
            .with_no_client_auth(),
    )
}

/// A REST client over HTTPS to `localhost:port`, one connection a request.
struct Https {
    tls: Arc<rustls::ClientConfig>,
    port: u16,
}

impl Https {
    /// Sends `req` on a new TLS connection that checks the server's certificate.
    async fn send(&self, req: hyper::Request<http_body_util::Full<hyper::body::Bytes>>) -> hyper::Response<hyper::body::Incoming> {
        let tcp = tokio::net::TcpStream::connect(("127.0.0.1", self.port)).await.unwrap();
        let tls =
            tokio_rustls::TlsConnector::from(self.tls.clone()).connect("localhost".try_into().unwrap(), tcp).await.expect("the server's certificate verifies");
        let (mut send, conn) = hyper::client::conn::http1::handshake(hyper_util::rt::TokioIo::new(tls)).await.unwrap();
        tokio::spawn(conn);
        tokio::time::timeout(Duration::from_secs(20), send.send_request(req)).await.unwrap().unwrap()
    }

    /// A JSON request to `localhost:port`; `auth` as the bearer token.
    fn request(&self, method: &str, path: &str, body: Option<Value>, auth: bool) -> hyper::Request<http_body_util::Full<hyper::body::Bytes>> {
        let mut req = hyper::Request::builder()
            .method(method)
            .uri(path)
            .header("host", format!("localhost:{}", self.port))
            .header("origin", format!("https://localhost:{}", self.port))
            .header("content-type", "application/json");
        if auth {
            req = req.header("authorization", format!("Bearer {TOKEN}"));
        }
        req.body(http_body_util::Full::new(hyper::body::Bytes::from(body.map(|b| b.to_string()).unwrap_or_default()))).unwrap()
    }

    async fn call(&self, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
        use http_body_util::BodyExt;
        let res = self.send(self.request(method, path, body, true)).await;
        let code = res.status().as_u16();
        let bytes = res.into_body().collect().await.unwrap().to_bytes();
        (code, serde_json::from_slice(&bytes).unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into())))
    }

    /// Signs in; the status and the `Set-Cookie` header.
    async fn sign_in(&self, name: &str, password: &str) -> (u16, String) {
        let res = self.send(self.request("POST", "/api/v1/session", Some(json!({"name": name, "password": password})), false)).await;
        let cookie = res.headers().get("set-cookie").and_then(|v| v.to_str().ok()).unwrap_or_default().to_string();
        (res.status().as_u16(), cookie)
    }

    async fn wait(&self, path: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let (code, v) = self.call("GET", path, None).await;
            if code == 200 && pred(&v) {
                return v;
            }
            assert!(Instant::now() < deadline, "timed out waiting on {path}: last {code} {v}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

/// The leaf certificate the server presents to a new connection now.
async fn presented(ca: &Ca, port: u16) -> Vec<u8> {
    let tcp = tokio::net::TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    let tls = tokio_rustls::TlsConnector::from(trusting(ca)).connect("localhost".try_into().unwrap(), tcp).await.unwrap();
    tls.get_ref().1.peer_certificates().unwrap()[0].to_vec()
}

fn agent(port: u16, ca: &std::path::Path, token_file: &std::path::Path, name: &str, dir: &std::path::Path) -> Proc {
    let spool = dir.join(format!("spool-{name}"));
    Proc(
        Command::new(agent_binary())
            .args(["run", "--server", &format!("https://localhost:{port}"), "--name", name, "--time-scale", "40"])
            .args(["--ca", ca.to_str().unwrap(), "--token-file", token_file.to_str().unwrap(), "--spool", spool.to_str().unwrap()])
            .env_remove("AROS_ROBOT_TOKEN")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(spool.with_extension("log")).map(Stdio::from).unwrap())
            .spawn()
            .unwrap(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trial_runs_over_tls_and_survives_a_certificate_renewal() {
    let dir = temp_dir("tls");
    let ca = Ca::new("AROS test CA");
    let ca_file = dir.join("ca.pem");
    std::fs::write(&ca_file, ca.pem()).unwrap();
    let (cert, key) = ca.server();
    let (cert_file, key_file) = (dir.join("server.crt"), dir.join("server.key"));
    std::fs::write(&cert_file, &cert).unwrap();
    std::fs::write(&key_file, &key).unwrap();
    let port = free_port();
    let _srv = server_with(
        &dir.join("aros.db"),
        port,
        1.0,
        &["--tls-cert", cert_file.to_str().unwrap(), "--tls-key", key_file.to_str().unwrap(), "--admin-password", "correct horse battery"],
    );
    let https = Https { tls: trusting(&ca), port };
    // Plain HTTP on the TLS port gets no API.
    let (code, _) = call(port, "GET", "/api/v1/robots", None).await;
    assert_ne!(code, 200, "cleartext is not served on the TLS listener");

    let (code, r) = https.call("POST", "/api/v1/robots", Some(json!({"name": "tls-1"}))).await;
    assert_eq!(code, 201, "{r}");
    let robot = r["id"].as_i64().unwrap();
    let token_file = dir.join("robot-token");
    std::fs::write(&token_file, format!("{}\n", r["token"].as_str().unwrap())).unwrap();
    let (_, o) = https.call("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": aros_agent::orchard::Orchard::simcoe().rows}))).await;
    let (code, p) = https.call("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 120.0}}))).await;
    assert_eq!(code, 201, "{p}");

    let _agent = agent(port, &ca_file, &token_file, "tls-1", &dir);
    https.wait(&format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;
    https.wait(&format!("/api/v1/robots/{robot}/readiness?path_id={}", p["id"]), Duration::from_secs(30), |v| v["ready"] == true).await;
    let (code, t) = https.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": p["id"], "controller": "pd", "seed": 2}))).await;
    assert_eq!(code, 201, "{t}");
    let id = t["id"].as_i64().unwrap();
    https.wait(&format!("/api/v1/trials/{id}"), Duration::from_secs(30), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 100).await;

    // Renew the certificate under the running trial: new key, same CA.
    let before = presented(&ca, port).await;
    let (cert2, key2) = ca.server();
    std::fs::write(&key_file, &key2).unwrap();
    std::fs::write(&cert_file, &cert2).unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while presented(&ca, port).await == before {
        assert!(Instant::now() < deadline, "the renewed certificate was not picked up");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let done = https.wait(&format!("/api/v1/trials/{id}"), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let after = https.wait(&format!("/api/v1/robots/{robot}"), Duration::from_secs(5), |_| true).await;
    assert_eq!(after["link"], "online");
    let log = std::fs::read_to_string(dir.join("spool-tls-1.log")).unwrap();
    assert!(!log.contains("link down"), "the agent's link never dropped:\n{log}");

    // An agent that trusts another CA is refused, and says why.
    let other = Ca::new("Another CA");
    let other_file = dir.join("other-ca.pem");
    std::fs::write(&other_file, other.pem()).unwrap();
    let (_, r2) = https.call("POST", "/api/v1/robots", Some(json!({"name": "tls-2"}))).await;
    let token2 = dir.join("robot-token-2");
    std::fs::write(&token2, r2["token"].as_str().unwrap()).unwrap();
    let _wrong = agent(port, &other_file, &token2, "tls-2", &dir);
    let deadline = Instant::now() + Duration::from_secs(15);
    let log = loop {
        let log = std::fs::read_to_string(dir.join("spool-tls-2.log")).unwrap_or_default();
        if log.matches("TLS with localhost failed").count() >= 2 {
            break log;
        }
        assert!(Instant::now() < deadline, "no retried TLS error in the agent's log:\n{log}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(log.contains("UnknownIssuer") || log.contains("unknown issuer"), "{log}");
    let (_, refused) = https.call("GET", &format!("/api/v1/robots/{}", r2["id"]), None).await;
    assert_ne!(refused["link"], "online", "{refused}");

    // The session cookie is Secure over the server's own TLS.
    let (code, cookie) = https.sign_in("admin", "correct horse battery").await;
    assert_eq!(code, 200);
    assert!(cookie.contains("; Secure"), "{cookie}");
}

#[test]
fn the_agent_refuses_to_send_its_token_in_cleartext_off_the_machine() {
    let out = Command::new(agent_binary()).args(["run", "--server", "http://192.0.2.1:8080", "--token", "t"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cleartext") && err.contains("192.0.2.1") && err.contains("--allow-insecure"), "{err}");
    assert!(err.contains("--token on the command line"), "a token in argv is warned about: {err}");
}

/// nginx from Debian (`AROS_NGINX`, set by the test script) with the
/// repository's own site file, `server/debian/nginx-aros.conf`, only its
/// listen address, upstream port and certificate paths replaced: an agent's
/// trial runs through it over WSS, a dashboard's live socket sees the
/// robot, and the session cookie comes back `Secure`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs nginx (AROS_NGINX); scripts/test.sh runs it"]
async fn a_trial_runs_through_the_documented_nginx_proxy() {
    let nginx = std::env::var("AROS_NGINX").expect("AROS_NGINX: the nginx binary (scripts/test.sh sets it)");
    let dir = temp_dir("nginx");
    let ca = Ca::new("AROS test CA");
    let ca_file = dir.join("ca.pem");
    std::fs::write(&ca_file, ca.pem()).unwrap();
    let (cert, key) = ca.server();
    std::fs::write(dir.join("server.crt"), &cert).unwrap();
    std::fs::write(dir.join("server.key"), &key).unwrap();
    let (port, tls_port) = (free_port(), free_port());
    let _srv = server_with(&dir.join("aros.db"), port, 1.0, &["--admin-password", "correct horse battery"]);

    let site = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/server/debian/nginx-aros.conf")).unwrap();
    let replaced = [
        ("listen 443 ssl http2;", format!("listen 127.0.0.1:{tls_port} ssl http2;")),
        ("server 127.0.0.1:8080 ", format!("server 127.0.0.1:{port} ")),
        ("/etc/aros/tls/fullchain.pem", dir.join("server.crt").display().to_string()),
        ("/etc/aros/tls/privkey.pem", dir.join("server.key").display().to_string()),
    ];
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/deploy.md")).unwrap();
    assert!(doc.contains(&site), "docs/deploy.md shows server/debian/nginx-aros.conf as it is");
    let mut site_here = site.clone();
    for (from, to) in &replaced {
        assert!(site_here.contains(from), "the site file has `{from}`");
        site_here = site_here.replace(from, to);
    }
    std::fs::write(dir.join("site.conf"), site_here).unwrap();
    let d = dir.display();
    let main = format!(
        "daemon off; master_process off; pid {d}/nginx.pid; error_log {d}/nginx-error.log info; events {{}}\n\
         http {{ access_log {d}/nginx-access.log; client_body_temp_path {d}/body; proxy_temp_path {d}/proxy;\n\
         fastcgi_temp_path {d}/fastcgi; uwsgi_temp_path {d}/uwsgi; scgi_temp_path {d}/scgi; include {d}/site.conf; }}\n"
    );
    std::fs::write(dir.join("nginx.conf"), main).unwrap();
    let _nginx = Proc(Command::new(&nginx).args(["-p", &d.to_string(), "-c", &format!("{d}/nginx.conf")]).stderr(Stdio::null()).spawn().unwrap());
    let https = Https { tls: trusting(&ca), port: tls_port };
    let deadline = Instant::now() + Duration::from_secs(10);
    let (code, r) = loop {
        if std::net::TcpStream::connect(("127.0.0.1", tls_port)).is_ok() {
            break https.call("POST", "/api/v1/robots", Some(json!({"name": "proxied"}))).await;
        }
        assert!(Instant::now() < deadline, "nginx did not start: {}", std::fs::read_to_string(dir.join("nginx-error.log")).unwrap_or_default());
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(code, 201, "{r}");
    let robot = r["id"].as_i64().unwrap();
    let token_file = dir.join("robot-token");
    std::fs::write(&token_file, r["token"].as_str().unwrap()).unwrap();
    let (_, o) = https.call("POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": aros_agent::orchard::Orchard::simcoe().rows}))).await;
    let (_, p) = https.call("POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 120.0}}))).await;
    let _agent = agent(tls_port, &ca_file, &token_file, "proxied", &dir);
    https.wait(&format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;

    // A dashboard's live socket through the proxy hears the robot.
    let mut req = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(format!("wss://localhost:{tls_port}/api/v1/live")).unwrap();
    req.headers_mut().insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    let connector = tokio_tungstenite::Connector::Rustls(trusting(&ca));
    let (mut live, _) = tokio_tungstenite::connect_async_tls_with_config(req, None, false, Some(connector)).await.expect("the live socket through nginx");

    https.wait(&format!("/api/v1/robots/{robot}/readiness?path_id={}", p["id"]), Duration::from_secs(30), |v| v["ready"] == true).await;
    let (code, t) = https.call("POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": p["id"], "controller": "smc", "seed": 4}))).await;
    assert_eq!(code, 201, "{t}");
    let mut statuses = 0;
    let heard = tokio::time::timeout(Duration::from_secs(20), async {
        use futures_util::StreamExt;
        while let Some(Ok(m)) = live.next().await {
            if let Ok(v) = serde_json::from_str::<Value>(m.to_text().unwrap_or("")) {
                if v["type"] == "status" && v["robot_id"] == robot {
                    statuses += 1;
                    if statuses >= 3 {
                        return;
                    }
                }
            }
        }
    })
    .await;
    assert!(heard.is_ok(), "robot statuses on the live socket through nginx ({statuses} seen)");
    let done = https.wait(&format!("/api/v1/trials/{}", t["id"]), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");

    // Signing in through the proxy sets a Secure cookie (X-Forwarded-Proto).
    let (code, cookie) = https.sign_in("admin", "correct horse battery").await;
    assert_eq!(code, 200);
    assert!(cookie.contains("; Secure"), "{cookie}");
}
