//! Controller benchmark: per-step time of each controller in closed loop on
//! the nominal model, and the paper's NMPC against CasADi + IPOPT and
//! CasADi's sqpmethod on the same problems, measured in the same run.
//!
//! `cargo bench -p aros-agent --bench controllers` (add `-- --quick` for a
//! short run). CasADi comes from `pip install casadi`; without it the peer
//! rows say so and the Rust rows are still printed.

use aros_agent::cli::ocp::{OcpLimits, OcpReference, OcpRequest};
use aros_agent::control::nmpc::{NmpcParams, Weights};
use aros_agent::control::{build, build_default, Controller, ControllerKind, ControllerParams};
use aros_agent::geometry::Pose;
use aros_agent::metrics::median_p99;
use aros_agent::model::rk4_step;
use aros_agent::ocp::{QpForm, QpSettings, SqpMode};
use aros_agent::reference::Trajectory;
use aros_agent::trajectories::{Circle, FigureEight};
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Instant;

struct Run {
    times_us: Vec<f64>,
    iterations: f64,
    requests: Vec<OcpRequest>,
}

/// Closed loop for `steps` control periods on each trajectory; times each
/// step. With `prepare`, the controller prepares each next step after the
/// timed one (between ticks, as the agent's loop does), so the time is the
/// feedback phase's.
fn closed_loop(c: &mut dyn Controller, steps: usize, record: bool, prepare: bool) -> Run {
    let trajs: [Box<dyn Trajectory>; 2] = [Box::new(FigureEight { size: 3.0, rate: 0.1 }), Box::new(Circle { radius: 1.35, speed: 0.5 })];
    let mut run = Run { times_us: Vec::new(), iterations: 0.0, requests: Vec::new() };
    let w = NmpcParams::default().weights;
    for traj in &trajs {
        c.reset();
        let mut pose = Pose::new(0.0, 0.5, 0.3);
        for k in 0..steps {
            let t = k as f64 * 0.2;
            let window = traj.window(t, 10, 0.2);
            if record {
                run.requests.push(OcpRequest {
                    horizon: 10,
                    dt: 0.2,
                    weights: Weights { q: w.q, r: w.r, p: Some(w.q) },
                    limits: OcpLimits { v_max: 1.0, w_max: 1.0 },
                    state: pose.to_array(),
                    reference: OcpReference {
                        states: window.samples.iter().map(|s| [s.x, s.y, s.theta]).collect(),
                        inputs: window.samples[..10].iter().map(|s| [s.v, s.omega]).collect(),
                    },
                });
            }
            let started = Instant::now();
            let out = c.step(t, &pose, &window);
            run.times_us.push(started.elapsed().as_secs_f64() * 1e6);
            run.iterations += out.diagnostics.iterations as f64;
            pose = rk4_step(&pose, &out.command, 0.2);
            if prepare {
                // The next step's t as the loop computes it: the same window bit for bit.
                c.prepare(&traj.window((k + 1) as f64 * 0.2, 10, 0.2));
            }
        }
    }
    run.iterations /= run.times_us.len() as f64;
    run
}

fn nmpc_variant(mode: SqpMode, form: QpForm, polish: bool, hot_start: bool) -> Box<dyn Controller> {
    let mut p = NmpcParams::default();
    p.solver.mode = mode;
    p.solver.qp_form = form;
    p.solver.polish = polish;
    p.solver.active_set_hot_start = hot_start;
    p.solver.hot_start_first_qp = hot_start;
    if !hot_start || !polish {
        // No active-set solve of any kind (the box-QP solver is one too),
        // or Clarabel's own answers.
        p.solver.box_qp_iterations = 0;
    }
    build(&ControllerParams::Nmpc(p)).unwrap()
}

fn casadi(solver: &str, requests: &[OcpRequest]) -> Result<serde_json::Value, String> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/casadi_ocp.py");
    let mut child = Command::new("python3")
        .args([script, "bench", "--solver", solver])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start python3: {e}"))?;
    let mut stdin = child.stdin.take().unwrap();
    for r in requests {
        writeln!(stdin, "{}", serde_json::to_string(r).unwrap()).map_err(|e| e.to_string())?;
    }
    drop(stdin);
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(err.lines().last().unwrap_or("failed").to_string());
    }
    serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())
}

/// One benchmark row: all its step times over all rounds, and its median per round.
struct Row {
    name: String,
    times: Vec<f64>,
    round_medians: Vec<f64>,
    iterations: f64,
}

impl Row {
    fn new(name: &str) -> Self {
        Self { name: name.to_string(), times: Vec::new(), round_medians: Vec::new(), iterations: 0.0 }
    }

    fn add(&mut self, times: &[f64], iterations: f64) {
        self.round_medians.push(median_p99(times.to_vec()).0);
        self.times.extend_from_slice(times);
        self.iterations = iterations;
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (steps, rounds) = if quick { (100, 2) } else { (300, 5) };
    println!("AROS controller benchmark: closed loop on the nominal model, T = 0.2 s, N = 10,");
    println!("{} steps per round (figure-eight + circle from a 0.5 m / 0.3 rad offset), {rounds} interleaved rounds.", 2 * steps);
    println!("Ratios are medians over rounds of (peer median / ours median) within the same round.\n");
    type Make = fn() -> Box<dyn Controller>;
    let mut configs: Vec<(String, Make)> = vec![
        ("pd (Table 1)".into(), || build_default("pd").unwrap()),
        ("clf (Table 1)".into(), || build_default("clf").unwrap()),
        ("smc (Table 1)".into(), || build_default("smc").unwrap()),
        ("nmpc (Table 1): converged, condensed".into(), || build_default("nmpc").unwrap()),
        ("tbnmpc (Table 1)".into(), || build_default("tbnmpc").unwrap()),
        ("mpsmc (Table 1)".into(), || build_default("mpsmc").unwrap()),
    ];
    configs.push(("nmpc converged, sparse QP".into(), || nmpc_variant(SqpMode::Converged, QpForm::Sparse, true, true)));
    configs.push(("nmpc converged, no polish, no box QP (Clarabel at 1e-9)".into(), || nmpc_variant(SqpMode::Converged, QpForm::Condensed, false, true)));
    configs.push(("nmpc converged, no hot start, no box QP".into(), || nmpc_variant(SqpMode::Converged, QpForm::Condensed, true, false)));
    configs
        .push(("nmpc converged, Clarabel only (1e-9, no polish, no active set)".into(), || nmpc_variant(SqpMode::Converged, QpForm::Condensed, false, false)));
    configs.push(("nmpc converged, tight Clarabel (1e-9, equilibrated, refined)".into(), || {
        let mut p = NmpcParams::default();
        p.solver.box_qp_iterations = 0;
        p.solver.qp = QpSettings { tol_gap: 1e-9, tol_feas: 1e-9, exact_tol: 1e-9, equilibrate: true, iterative_refinement: true, ..QpSettings::default() };
        build(&ControllerParams::Nmpc(p)).unwrap()
    }));
    configs.push(("nmpc converged, no first-QP hot start, no box QP".into(), || {
        let mut p = NmpcParams::default();
        p.solver.hot_start_first_qp = false;
        p.solver.box_qp_iterations = 0;
        build(&ControllerParams::Nmpc(p)).unwrap()
    }));
    configs.push(("nmpc converged, no box QP (Clarabel when the hot start fails)".into(), || {
        let mut p = NmpcParams::default();
        p.solver.box_qp_iterations = 0;
        build(&ControllerParams::Nmpc(p)).unwrap()
    }));
    configs.push(("nmpc converged, full steps (no line search)".into(), || {
        let mut p = NmpcParams::default();
        p.solver.globalization = aros_agent::ocp::Globalization::FullStep;
        build(&ControllerParams::Nmpc(p)).unwrap()
    }));
    configs.push(("nmpc RTI, condensed QP".into(), || nmpc_variant(SqpMode::RealTimeIteration, QpForm::Condensed, true, true)));
    configs.push(("nmpc RTI, sparse QP".into(), || nmpc_variant(SqpMode::RealTimeIteration, QpForm::Sparse, true, true)));
    configs.push(("nmpc converged, prepared between steps (the agent's way)".into(), || build_default("nmpc").unwrap()));
    configs.push(("nmpc RTI, condensed, prepared: feedback phase only".into(), || nmpc_variant(SqpMode::RealTimeIteration, QpForm::Condensed, true, true)));
    configs.push(("tbnmpc prepared between steps (the agent's way)".into(), || build_default("tbnmpc").unwrap()));
    configs.push(("mpsmc prepared between steps (the agent's way)".into(), || build_default("mpsmc").unwrap()));
    let _ = ControllerKind::ALL;
    let mut rows: Vec<Row> = configs.iter().map(|(n, _)| Row::new(n)).collect();
    let names: Vec<String> = configs.iter().map(|(n, _)| n.clone()).collect();
    let mut peers = [Row::new("casadi ipopt (via Python)"), Row::new("casadi sqpmethod+qrqp (via Python)")];
    let mut peer_errors = [None, None];
    let mut problems = 0;
    for _ in 0..rounds {
        let mut requests = Vec::new();
        for (i, (_, make)) in configs.iter().enumerate() {
            let mut c = make();
            let run = closed_loop(c.as_mut(), steps, i == 3, names[i].contains("prepared"));
            if i == 3 {
                requests = run.requests.clone();
            }
            rows[i].add(&run.times_us, run.iterations);
        }
        problems = requests.len();
        for (j, solver) in ["ipopt", "sqpmethod"].iter().enumerate() {
            match casadi(solver, &requests) {
                Ok(v) => {
                    let m = v["median_us"].as_f64().unwrap_or(f64::NAN);
                    peers[j].round_medians.push(m);
                    peers[j].times.push(m);
                    peers[j].iterations = v["failures"].as_f64().unwrap_or(f64::NAN);
                    peers[j].times.push(v["p99_us"].as_f64().unwrap_or(f64::NAN));
                }
                Err(e) => peer_errors[j] = Some(e),
            }
        }
    }
    println!("{:<60} {:>11} {:>11} {:>9}", "controller", "median µs", "p99 µs", "SQP its");
    for r in &rows {
        let (m, p) = median_p99(r.times.clone());
        println!("{:<60} {m:>11.1} {p:>11.1} {:>9.2}", r.name, r.iterations);
    }
    let by_name = |name: &str| &rows.iter().find(|r| r.name.starts_with(name)).expect("bench row").round_medians;
    let within = |a: &str, b: &str| median_p99(by_name(a).iter().zip(by_name(b)).map(|(x, y)| x / y).collect()).0;
    println!("\nTube controllers against the NMPC (median over rounds of the ratio of medians in the round):");
    for (tube, nmpc) in [
        ("tbnmpc (Table 1)", "nmpc (Table 1)"),
        ("mpsmc (Table 1)", "nmpc (Table 1)"),
        ("tbnmpc prepared", "nmpc converged, prepared"),
        ("mpsmc prepared", "nmpc converged, prepared"),
    ] {
        println!("{:<60} {:>11.2}x", format!("{tube} / {nmpc}"), within(tube, nmpc));
    }
    println!("\nPeers on the same {problems} problems per round (the states the converged NMPC met), warm-started by shifting:");
    let ours = by_name("nmpc (Table 1)");
    let rti = by_name("nmpc RTI, condensed");
    let cold_first = by_name("nmpc converged, no first-QP hot start");
    for (j, peer) in peers.iter().enumerate() {
        if let Some(e) = &peer_errors[j] {
            println!("{:<60} not measured: {e} (pip install casadi)", peer.name);
            continue;
        }
        let med = median_p99(peer.round_medians.clone()).0;
        let ratio = |mine: &Vec<f64>| median_p99(peer.round_medians.iter().zip(mine).map(|(p, o)| p / o).collect()).0;
        println!(
            "{:<60} {med:>11.1} {:>11}   converged NMPC {:.1}x faster, RTI {:.1}x, without the first-QP hot start {:.1}x (failures {})",
            peer.name,
            "",
            ratio(ours),
            ratio(rti),
            ratio(cold_first),
            peer.iterations
        );
    }
}
