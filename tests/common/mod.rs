//! What the tests with real processes share, in the root package's
//! `tests/` and in `server/tests/` (which include this file by path): one
//! way to start a test `aros-server` and `aros-agent` on loopback, a REST
//! client, bounded waits.
#![allow(dead_code)]

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const TOKEN: &str = "aros_op_fleet_test";

pub struct Proc(pub Child);
impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A test's scratch directory (database, spools, logs). It is removed when
/// the test passes and kept, with its path printed, when it fails, so the
/// server's log can be read.
pub struct Scratch(Option<tempfile::TempDir>);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        self.0.as_ref().expect("present until drop").path()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(d) = self.0.take() {
            if std::thread::panicking() {
                eprintln!("kept the failed test's files in {}", d.keep().display());
            }
        }
    }
}

pub fn temp_dir(tag: &str) -> Scratch {
    Scratch(Some(tempfile::Builder::new().prefix(&format!("aros-fleet-{tag}-")).tempdir().expect("a scratch directory")))
}

/// A free port, never one handed to another test of this binary: a test
/// that restarts its server leaves its port free between runs, and another
/// test must not take it then.
pub fn free_port() -> u16 {
    static GIVEN: std::sync::Mutex<Vec<u16>> = std::sync::Mutex::new(Vec::new());
    loop {
        let p = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let mut given = GIVEN.lock().unwrap();
        if !given.contains(&p) {
            given.push(p);
            return p;
        }
    }
}

/// Starts aros-server and waits for its listening line.
pub fn server(db: &std::path::Path, port: u16, demo: usize, scale: f64) -> Proc {
    let n = demo.to_string();
    let flags = ["--demo", "--demo-robots", &n];
    server_with(db, port, scale, if demo > 0 { &flags } else { &[] })
}

/// The database of the test file `db`: that SQLite file, or with
/// `AROS_TEST_POSTGRES` set (scripts/test.sh's second pass) a PostgreSQL
/// database of its own, the same one for the same file.
pub fn database(db: &std::path::Path) -> String {
    let db = db.to_path_buf();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(aros_server::store::db::scratch_database(&db)).expect("a scratch database on AROS_TEST_POSTGRES")
    })
    .join()
    .unwrap()
}

/// [`server`] with extra flags (`--demo --demo-robots 0`: the demo's orchard and paths, no robots).
pub fn server_with(db: &std::path::Path, port: u16, scale: f64, extra: &[&str]) -> Proc {
    server_on(&database(db), db, port, scale, extra)
}

/// Starts aros-server on the database `url` (a file or a PostgreSQL URL),
/// its log and scratch files beside `db`, and waits for its listening line.
pub fn server_on(url: &str, db: &std::path::Path, port: u16, scale: f64, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(binary("aros-server"));
    cmd.args(["--db", url, "--listen", &format!("127.0.0.1:{port}"), "--time-scale", &scale.to_string()])
        .args(extra)
        .env("AROS_ADMIN_TOKEN", TOKEN)
        // On PostgreSQL the demo fleet spools under the temp directory
        // (`demo_spool` in main.rs): the test's own, removed with it.
        .env("TMPDIR", db.parent().unwrap_or(std::path::Path::new(".")))
        .stdout(Stdio::piped())
        .stderr(std::fs::OpenOptions::new().create(true).append(true).open(db.with_extension("log")).map(Stdio::from).unwrap_or(Stdio::null()));
    let mut child = cmd.spawn().unwrap();
    let out = child.stdout.take().unwrap();
    let mut lines = BufReader::new(out).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.contains("listening on"), "{first}");
    std::thread::spawn(move || for _ in lines {});
    Proc(child)
}

/// A workspace binary (`aros-server`, `aros-agent`) beside this test's
/// own executable (`target/<profile>/deps/…`). `cargo test --workspace`
/// builds both; a test run on its own (`cargo test --test fleet`) builds
/// them here first, once.
pub fn binary(name: &str) -> std::path::PathBuf {
    static BUILT: std::sync::Once = std::sync::Once::new();
    let exe = std::env::current_exe().expect("the test's own path");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target/<profile>");
    let p = dir.join(name);
    if !dir.join("aros-server").exists() || !dir.join("aros-agent").exists() {
        BUILT.call_once(|| {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let ok = Command::new(cargo).args(["build", "-p", "aros-server", "-p", "aros-agent", "--bins"]).status().is_ok_and(|s| s.success());
            assert!(ok, "cannot build aros-server and aros-agent for the test");
        });
    }
    assert!(p.exists(), "{} is missing: run `cargo test --workspace` (it builds the binaries too)", p.display());
    p
}

pub fn agent_binary() -> std::path::PathBuf {
    binary("aros-agent")
}

/// `aros-agent run` as robot `field-1` with `token` on the server at
/// `port`, its spool in `spool` and its log beside it (`spool.log`), at
/// `scale` × real time.
pub fn external_agent(port: u16, token: &str, spool: &std::path::Path, scale: &str) -> Proc {
    external_agent_with(port, token, spool, scale, &[])
}

/// [`external_agent`] with more flags (`--initial-pose X,Y,THETA`).
pub fn external_agent_with(port: u16, token: &str, spool: &std::path::Path, scale: &str, extra: &[&str]) -> Proc {
    Proc(
        Command::new(agent_binary())
            .args(["run", "--server", &format!("http://127.0.0.1:{port}"), "--name", "field-1", "--time-scale", scale, "--spool", spool.to_str().unwrap()])
            .args(extra)
            .env("AROS_ROBOT_TOKEN", token)
            .stdout(Stdio::null())
            .stderr(std::fs::OpenOptions::new().create(true).append(true).open(spool.with_extension("log")).map(Stdio::from).unwrap_or(Stdio::null()))
            .spawn()
            .unwrap(),
    )
}

pub async fn call(port: u16, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let c = reqwest::Client::new();
    let mut r = c.request(method.parse().unwrap(), format!("http://127.0.0.1:{port}{path}")).bearer_auth(TOKEN).timeout(Duration::from_secs(20));
    if let Some(b) = body {
        r = r.json(&b);
    }
    match r.send().await {
        Ok(resp) => {
            let s = resp.status().as_u16();
            let t = resp.text().await.unwrap_or_default();
            (s, serde_json::from_str(&t).unwrap_or(Value::String(t)))
        }
        Err(e) => (0, Value::String(e.to_string())),
    }
}

pub async fn wait_for(port: u16, path: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (code, v) = call(port, "GET", path, None).await;
        if code == 200 && pred(&v) {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting on {path}: last {code} {v}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

pub async fn telemetry_csv(port: u16, trial: i64) -> String {
    let url = format!("http://127.0.0.1:{port}/api/v1/trials/{trial}/telemetry?format=csv");
    reqwest::Client::new().get(url).bearer_auth(TOKEN).send().await.unwrap().text().await.unwrap()
}

/// An in-process server's config on `dir`'s database, with `admin` as the
/// admin token, no demo fleet and no dashboard.
pub fn config(dir: &std::path::Path, admin: &str) -> aros_server::config::Config {
    aros_server::config::Config {
        db: database(&dir.join("aros.db")),
        listen: "127.0.0.1:0".into(),
        admin_token: Some(admin.into()),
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
    }
}

/// How long a test waits for a robot to become ready: the simulated
/// receiver drops to RTK float for 60 s on average (sensors/gnss.rs), and
/// the fix must then hold `rtk_hold_s` again.
const READY_WITHIN: Duration = Duration::from_secs(300);

/// Waits until `robot` passes its readiness checks for `path` (a parked
/// robot's RTK fix must hold `rtk_hold_s` first).
#[allow(dead_code)]
pub async fn wait_ready(port: u16, robot: i64, path: i64) -> Value {
    wait_for(port, &format!("/api/v1/robots/{robot}/readiness?path_id={path}"), READY_WITHIN, |v| v["ready"] == true).await
}

/// `POST /api/v1/trials` with `body` as an operator does it: once the robot
/// is ready, and again if it stopped being ready in between (a fix dropped
/// to float between the check and the start: 409 `not_ready`). Returns the
/// created trial.
#[allow(dead_code)]
pub async fn start_when_ready(port: u16, body: Value) -> Value {
    let (robot, path) = (body["robot_id"].as_i64().unwrap(), body["path_id"].as_i64().unwrap());
    let deadline = Instant::now() + READY_WITHIN;
    loop {
        wait_ready(port, robot, path).await;
        let (code, t) = call(port, "POST", "/api/v1/trials", Some(body.clone())).await;
        if code == 201 {
            return t;
        }
        assert!(code == 409 && t["error"] == "not_ready" && Instant::now() < deadline, "{code} {t}");
    }
}

/// Two trials' metrics, number by number, within `rel` of each other (and
/// 1 mm / 1 mrad absolute): a robot's trial begins from its own EKF
/// estimate, a few millimetres from the path's start where a fresh local
/// run begins, so the two agree closely but not to the last bit.
#[allow(dead_code)]
pub fn assert_metrics_close(stored: &Value, local: &Value, rel: f64) {
    fn walk(a: &Value, b: &Value, at: &str, rel: f64) {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                assert_eq!(x.len(), y.len(), "{at}: {a} vs {b}");
                for (k, v) in x {
                    walk(v, &y[k], &format!("{at}.{k}"), rel);
                }
            }
            (Value::Array(x), Value::Array(y)) => {
                assert_eq!(x.len(), y.len(), "{at}");
                for (i, (p, q)) in x.iter().zip(y).enumerate() {
                    walk(p, q, &format!("{at}[{i}]"), rel);
                }
            }
            (Value::Number(p), Value::Number(q)) => {
                let (p, q) = (p.as_f64().unwrap(), q.as_f64().unwrap());
                assert!((p - q).abs() <= 1e-3 + rel * q.abs().max(p.abs()), "{at}: stored {p}, local {q}");
            }
            _ => assert_eq!(a, b, "{at}"),
        }
    }
    walk(stored, local, "metrics", rel);
}
