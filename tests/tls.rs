//! The link over TLS, with real processes on loopback: a test CA and the
//! server's certificate made here (rcgen), `aros-server --tls-cert
//! --tls-key`, and `aros-agent run --server https://… --ca …` with its
//! token in a file. A trial runs end to end; the server's certificate is
//! renewed under a connected agent and the link stays up; an agent that
//! trusts another CA is refused, with the host and the reason in its log;
//! an agent told to send its token in cleartext to another host refuses.

mod common;

use common::*;
use serde_json::json;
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

/// An HTTPS client that trusts `ca`.
fn client(ca: &Ca) -> reqwest::Client {
    let mut roots = rustls::RootCertStore::empty();
    roots.add(self_der(ca)).unwrap();
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    // reqwest checks that a process-wide provider exists even when handed a configuration.
    let _ = rustls::crypto::CryptoProvider::install_default(provider.as_ref().clone());
    let tls = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    reqwest::Client::builder().tls_backend_preconfigured(tls).build().unwrap()
}

fn self_der(ca: &Ca) -> rustls::pki_types::CertificateDer<'static> {
    ca.cert.der().clone()
}

/// The leaf certificate the server presents to a new connection now.
async fn presented(ca: &Ca, port: u16) -> Vec<u8> {
    let mut roots = rustls::RootCertStore::empty();
    roots.add(self_der(ca)).unwrap();
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let tcp = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut conn = rustls::ClientConnection::new(Arc::new(config), "localhost".try_into().unwrap()).unwrap();
    let mut tcp = tcp;
    while conn.is_handshaking() {
        conn.complete_io(&mut tcp).unwrap();
    }
    conn.peer_certificates().unwrap()[0].to_vec()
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
    let _srv = server_with(&dir.join("aros.db"), port, 1.0, &["--tls-cert", cert_file.to_str().unwrap(), "--tls-key", key_file.to_str().unwrap()]);
    let https = client(&ca);
    let base = format!("https://localhost:{port}");
    // Plain HTTP on the TLS port gets no API.
    let (code, _) = call(port, "GET", "/api/v1/robots", None).await;
    assert_ne!(code, 200, "cleartext is not served on the TLS listener");

    let (code, r) = call_at(&https, &base, "POST", "/api/v1/robots", Some(json!({"name": "tls-1"}))).await;
    assert_eq!(code, 201, "{r}");
    let robot = r["id"].as_i64().unwrap();
    let token_file = dir.join("robot-token");
    std::fs::write(&token_file, format!("{}\n", r["token"].as_str().unwrap())).unwrap();
    let (_, o) = call_at(&https, &base, "POST", "/api/v1/orchards", Some(json!({"name": "Simcoe", "rows": aros_agent::orchard::Orchard::simcoe().rows}))).await;
    let (code, p) = call_at(&https, &base, "POST", "/api/v1/paths", Some(json!({"orchard_id": o["id"], "spec": {"target_duration": 120.0}}))).await;
    assert_eq!(code, 201, "{p}");

    let _agent = agent(port, &ca_file, &token_file, "tls-1", &dir);
    wait_at(&https, &base, &format!("/api/v1/robots/{robot}"), Duration::from_secs(20), |v| v["link"] == "online").await;
    let (code, t) = call_at(&https, &base, "POST", "/api/v1/trials", Some(json!({"robot_id": robot, "path_id": p["id"], "controller": "pd", "seed": 2}))).await;
    assert_eq!(code, 201, "{t}");
    let id = t["id"].as_i64().unwrap();
    wait_at(&https, &base, &format!("/api/v1/trials/{id}"), Duration::from_secs(30), |v| v["telemetry_samples"].as_u64().unwrap_or(0) > 100).await;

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
    let done = wait_at(&https, &base, &format!("/api/v1/trials/{id}"), Duration::from_secs(120), |v| v["status"] != "queued" && v["status"] != "running").await;
    assert_eq!(done["status"], "completed", "{done}");
    let after = wait_at(&https, &base, &format!("/api/v1/robots/{robot}"), Duration::from_secs(5), |_| true).await;
    assert_eq!(after["link"], "online");
    let log = std::fs::read_to_string(dir.join("spool-tls-1.log")).unwrap();
    assert!(!log.contains("link down"), "the agent's link never dropped:\n{log}");

    // An agent that trusts another CA is refused, and says why.
    let other = Ca::new("Another CA");
    let other_file = dir.join("other-ca.pem");
    std::fs::write(&other_file, other.pem()).unwrap();
    let (_, r2) = call_at(&https, &base, "POST", "/api/v1/robots", Some(json!({"name": "tls-2"}))).await;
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
    let (_, refused) = call_at(&https, &base, "GET", &format!("/api/v1/robots/{}", r2["id"]), None).await;
    assert_ne!(refused["link"], "online", "{refused}");
}

#[test]
fn the_agent_refuses_to_send_its_token_in_cleartext_off_the_machine() {
    let out = Command::new(agent_binary()).args(["run", "--server", "http://192.0.2.1:8080", "--token", "t"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cleartext") && err.contains("192.0.2.1") && err.contains("--allow-insecure"), "{err}");
    assert!(err.contains("--token on the command line"), "a token in argv is warned about: {err}");
}
