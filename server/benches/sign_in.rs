//! The sign-in flood benchmark: a release `aros-server` on 127.0.0.1 and
//! 500 sign-in attempts with wrong passwords at once, from 250 loopback
//! source addresses (127.0.1.1 …, two attempts each), so that the
//! per-address throttle does not answer them before Argon2 runs, each for
//! its own account name, so that the per-account one does not either: what is
//! measured is the bounded hashing pool (`aros_server::accounts::hashing`).
//! It prints how the attempts were answered, the time to answer them all
//! (p50/p99/max of one attempt), and the server's resident memory before,
//! at its peak (`VmHWM`) and after, from `/proc/<pid>/status`.
//!
//! ```sh
//! cargo bench -p aros-server --bench sign_in
//! cargo bench -p aros-server --bench sign_in -- --attempts 1000
//! ```
//! Traffic goes only to loopback; every wait is bounded.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TOKEN: &str = "aros_op_sign_in_bench";

/// `VmRSS` and `VmHWM` of `pid` [MiB].
fn memory(pid: u32) -> (f64, f64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_whitespace().nth(1)).and_then(|k| k.parse::<f64>().ok()).unwrap_or(f64::NAN) / 1024.0
    };
    (field("VmRSS:"), field("VmHWM:"))
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let attempts: usize = args.iter().position(|a| a == "--attempts").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(500);
    let dir = tempfile::Builder::new().prefix("aros-sign-in-bench-").tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_aros-server"))
        .args(["--db", dir.path().join("aros.db").to_str().unwrap(), "--listen", &format!("127.0.0.1:{port}"), "--max-connections", "4096"])
        .arg("--web-dir")
        .arg(dir.path())
        .env("AROS_ADMIN_TOKEN", TOKEN)
        .env("AROS_ADMIN_PASSWORD", "the right admin password")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("aros-server starts");
    common::wait_listening(&mut child);
    let pid = child.id();
    std::thread::sleep(Duration::from_millis(500));
    let (before, _) = memory(pid);
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    let (mut latencies, codes, elapsed) = rt.block_on(async move {
        let t0 = Instant::now();
        let tasks: Vec<_> = (0..attempts)
            .map(|i| {
                tokio::spawn(async move {
                    let source = std::net::IpAddr::V4(std::net::Ipv4Addr::new(127, 0, 1 + (i / 2 / 250) as u8, 1 + ((i / 2) % 250) as u8));
                    let c = reqwest::Client::builder().local_address(source).build().unwrap();
                    let body = serde_json::json!({"name": format!("user-{i}"), "password": "a wrong password"});
                    let t = Instant::now();
                    let r = c.post(format!("http://127.0.0.1:{port}/api/v1/session")).json(&body).timeout(Duration::from_secs(120)).send().await;
                    (r.map(|r| r.status().as_u16()).unwrap_or(0), t.elapsed().as_secs_f64() * 1e3)
                })
            })
            .collect();
        let mut codes = std::collections::BTreeMap::<u16, usize>::new();
        let mut lat = Vec::new();
        for t in tasks {
            let (code, ms) = t.await.unwrap();
            *codes.entry(code).or_default() += 1;
            lat.push(ms);
        }
        (lat, codes, t0.elapsed())
    });
    std::thread::sleep(Duration::from_millis(500));
    let (after, peak) = memory(pid);
    let _ = child.kill();
    let _ = child.wait();
    println!(
        "AROS sign-in flood: {attempts} wrong sign-ins at once from {} loopback addresses, {} cores",
        attempts.div_ceil(2),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0)
    );
    println!("answers (status: count): {codes:?} (0: no answer)");
    println!(
        "all answered in {:.2} s; one attempt p50 {:.0} ms, p99 {:.0} ms, max {:.0} ms",
        elapsed.as_secs_f64(),
        percentile(&mut latencies, 0.5),
        percentile(&mut latencies, 0.99),
        percentile(&mut latencies, 1.0)
    );
    println!("server RSS: {before:.1} MiB before, {peak:.1} MiB at its peak, {after:.1} MiB after");
}
