//! `aros-agent ocp`: one NMPC optimal control problem per JSON line in, one
//! solution per JSON line out, solved to convergence, so that any other
//! solver (CasADi + IPOPT in `scripts/casadi_ocp.py`) can check the result.
//!
//! Input (unknown fields ignored):
//! ```json
//! {"horizon": 10, "dt": 0.2,
//!  "weights": {"q": [1,1,1.3], "r": [0.5,0.5], "p": [1,1,1.3]},
//!  "limits": {"v_max": 1, "w_max": 1},
//!  "state": [x, y, theta],
//!  "reference": {"states": [[x,y,theta], ...N+1], "inputs": [[v,w], ...N]}}
//! ```
//! Output: `{"inputs", "states", "cost", "iterations", "status", "solve_us"}`,
//! or `{"error": "..."}` for a line that cannot be solved.
//! The cost is Σ‖q_k − q_r,k‖²_Q + ‖u_k − u_r,k‖²_R + ‖q_N − q_r,N‖²_P,
//! heading errors wrapped; reference headings may carry any multiple of 2π.

use crate::control::check::{self, ParamError};
use crate::control::nmpc::{validate_common, Weights};
use crate::control::Limits;
use crate::ocp::{ColdStart, Hessian, OcpData, OcpStructure, QpSettings, SqpMode, SqpSettings, SqpSolver};
use crate::reference::{ReferenceSample, ReferenceWindow};
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Reference trajectory of an OCP request.
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct OcpReference {
    pub states: Vec<[f64; 3]>,
    pub inputs: Vec<[f64; 2]>,
}

/// Limits as the request spells them (unknown fields ignored).
#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
pub struct OcpLimits {
    pub v_max: f64,
    pub w_max: f64,
}

/// One OCP request line.
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct OcpRequest {
    pub horizon: usize,
    pub dt: f64,
    pub weights: Weights,
    pub limits: OcpLimits,
    pub state: [f64; 3],
    pub reference: OcpReference,
}

/// One OCP solution line.
#[derive(Debug, Clone, Deserialize, Serialize)]
pub struct OcpResponse {
    pub inputs: Vec<[f64; 2]>,
    pub states: Vec<[f64; 3]>,
    pub cost: f64,
    /// SQP iterations of the returned solution's start.
    pub iterations: u32,
    /// SQP iterations of every start of the multi-start.
    pub total_iterations: u32,
    /// The start the returned solution came from.
    pub start: ColdStart,
    pub status: String,
    /// Exact-penalty merit, primal residual (largest defect) and dual
    /// residual (input stationarity) at the solution.
    pub merit: f64,
    pub primal_residual: f64,
    pub dual_residual: f64,
    pub solve_us: f64,
}

/// Either a solution or an error line.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum OcpLine {
    Solved(OcpResponse),
    Error { error: String },
}

// `Weights` denies unknown fields for controller params; requests ignore them.
#[derive(Deserialize)]
struct LenientWeights {
    q: [f64; 3],
    r: [f64; 2],
    #[serde(default)]
    p: Option<[f64; 3]>,
}

#[derive(Deserialize)]
struct LenientRequest {
    horizon: usize,
    dt: f64,
    weights: LenientWeights,
    limits: OcpLimits,
    state: [f64; 3],
    reference: OcpReference,
}

/// Why a request line was refused.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("invalid OCP request: {0}")]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Param(#[from] ParamError),
}

/// Parses and validates one request line.
pub fn parse_request(line: &str) -> Result<OcpRequest, RequestError> {
    let r: LenientRequest = serde_json::from_str(line)?;
    let req = OcpRequest {
        horizon: r.horizon,
        dt: r.dt,
        weights: Weights { q: r.weights.q, r: r.weights.r, p: r.weights.p },
        limits: r.limits,
        state: r.state,
        reference: r.reference,
    };
    validate(&req)?;
    Ok(req)
}

fn validate(r: &OcpRequest) -> Result<(), ParamError> {
    let limits = Limits { v_max: r.limits.v_max, w_max: r.limits.w_max };
    validate_common(r.horizon, r.dt, &limits, &SqpSettings::default())?;
    r.weights.validate("weights.")?;
    for (i, v) in r.state.iter().enumerate() {
        check::finite(&format!("state[{i}]"), *v)?;
    }
    let n = r.horizon;
    if r.reference.states.len() != n + 1 {
        return Err(ParamError::Invalid {
            name: "reference.states".into(),
            message: format!("expected horizon + 1 = {} states, got {}", n + 1, r.reference.states.len()),
        });
    }
    if r.reference.inputs.len() != n {
        return Err(ParamError::Invalid {
            name: "reference.inputs".into(),
            message: format!("expected horizon = {n} inputs, got {}", r.reference.inputs.len()),
        });
    }
    for (k, s) in r.reference.states.iter().enumerate() {
        for v in s {
            check::finite(&format!("reference.states[{k}]"), *v)?;
        }
    }
    for (k, u) in r.reference.inputs.iter().enumerate() {
        for v in u {
            check::finite(&format!("reference.inputs[{k}]"), *v)?;
        }
    }
    Ok(())
}

/// Solves a validated request to convergence.
/// The problem `ocp` solves for a request: structure, solver settings
/// (converged, step tolerance 1e-10, exact Hessian, QPs at 1e-10) and data,
/// the reference headings unwrapped next to the state's.
pub fn ocp_problem(r: &OcpRequest) -> (OcpStructure, SqpSettings, OcpData) {
    let n = r.horizon;
    // Unwrap the reference headings next to the initial heading.
    let window = ReferenceWindow::new(
        (0..=n)
            .map(|k| {
                let s = r.reference.states[k];
                let u = if k < n { r.reference.inputs[k] } else { [0.0, 0.0] };
                ReferenceSample { t: k as f64 * r.dt, x: s[0], y: s[1], theta: s[2], v: u[0], omega: u[1] }
            })
            .collect(),
    );
    let (xr, ur) = crate::control::nmpc::references_from_window(&window, n, r.state[2]);
    let structure = OcpStructure { horizon: n, dt: r.dt, cost: r.weights.cost(), state_box: None, terminal_box: None };
    let settings = SqpSettings {
        mode: SqpMode::Converged,
        max_iterations: 100,
        step_tolerance: 1e-10,
        hessian: Hessian::Exact,
        qp: QpSettings { tol_gap: 1e-10, tol_feas: 1e-10, exact_tol: 1e-10, ..Default::default() },
        ..Default::default()
    };
    let data = OcpData::new(&structure, Vector3::from(r.state), xr, ur, Vector2::new(r.limits.v_max, r.limits.w_max));
    (structure, settings, data)
}

/// One start's solution: its summary, the start, its states and inputs.
type Candidate = (crate::ocp::SqpResult, ColdStart, Vec<Vector3<f64>>, Vec<Vector2<f64>>);

/// Iterations each start runs per round of the multi-start.
const SEGMENT: u32 = 1;

/// A start whose iterate has come this close (∞-norm over states and
/// inputs) to a solution already found is in that solution's basin, where
/// the SQP converges at Newton's rate to the same minimum: it is stopped.
const SAME_BASIN: f64 = 5e-2;

/// Iterations a start may still take once another start has converged: a
/// start that needs more is far from its minimum, and the fixture's starts
/// that reach the best minimum need at most 25 (`tests/ocp_hard.rs`).
const LATER_CAP: u32 = 30;

/// One start of the multi-start, in progress.
struct Run {
    start: ColdStart,
    sqp: SqpSolver,
    iterations: u32,
}

pub fn solve_request(r: &OcpRequest) -> OcpResponse {
    let started = Instant::now();
    let (structure, settings, data) = ocp_problem(r);
    let cap = settings.max_iterations;
    // Multi-start: a cold problem far from its reference has local minima
    // (turning left or right into it), so every start of `ColdStart::ALL`
    // is solved and the lowest converged cost kept. The starts advance
    // together, `SEGMENT` iterations a round; a start that finishes
    // (converged, failed or at the cap) is a candidate, and a start that
    // enters a candidate's basin is stopped, being the same minimum, which
    // the candidate reached in fewer iterations.
    let mut runs: Vec<Run> = ColdStart::ALL
        .iter()
        .map(|&start| {
            let mut sqp = SqpSolver::new(structure.clone(), settings);
            sqp.initialize_with(&data, start);
            Run { start, sqp, iterations: 0 }
        })
        .collect();
    let mut found: Vec<Candidate> = Vec::new();
    let mut total_iterations = 0;
    while !runs.is_empty() {
        // Once a start has converged, the others get `LATER_CAP` iterations.
        let cap = if found.iter().any(|c| c.0.status.is_success()) { LATER_CAP.min(cap) } else { cap };
        let mut i = 0;
        while i < runs.len() {
            let run = &mut runs[i];
            run.sqp.set_max_iterations(SEGMENT.min(cap.saturating_sub(run.iterations)).max(1));
            let mut res = run.sqp.iterate(&data);
            run.iterations += res.iterations;
            total_iterations += res.iterations;
            if res.status != crate::ocp::SqpStatus::MaxIterations || run.iterations >= cap {
                res.iterations = run.iterations;
                run.sqp.report(&data, &mut res);
                let run = runs.swap_remove(i);
                found.push((res, run.start, run.sqp.states().to_vec(), run.sqp.inputs().to_vec()));
            } else {
                i += 1;
            }
        }
        runs.retain(|run| !found.iter().any(|c| same_basin(&run.sqp, c)));
        // Two starts in one basin are one: the later of them stops.
        let mut j = 1;
        while j < runs.len() {
            if runs[..j].iter().any(|r| close(&r.sqp, runs[j].sqp.states(), runs[j].sqp.inputs())) {
                runs.remove(j);
            } else {
                j += 1;
            }
        }
    }
    // Lowest cost among the successful candidates; of candidates at one
    // minimum (cost within 1e-9 relative), the first found took the fewest
    // iterations.
    let better = |a: &Candidate, b: &Candidate| {
        let same_minimum = (a.0.cost - b.0.cost).abs() <= 1e-9 * b.0.cost.abs().max(1e-12);
        match (a.0.status.is_success(), b.0.status.is_success()) {
            (true, false) => true,
            (false, true) => false,
            _ if same_minimum => a.0.iterations < b.0.iterations,
            _ => a.0.cost < b.0.cost,
        }
    };
    let mut best = 0;
    for i in 1..found.len() {
        if better(&found[i], &found[best]) {
            best = i;
        }
    }
    let (res, start, xs, us) = found.swap_remove(best);
    let mut sqp = SqpSolver::new(structure, settings);
    sqp.set_iterate(&xs, &us);
    let status = serde_json::to_value(res.status).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
    OcpResponse {
        inputs: sqp.inputs().iter().map(|u| [u[0], u[1]]).collect(),
        states: sqp.states().iter().map(|x| [x[0], x[1], x[2]]).collect(),
        cost: res.cost,
        iterations: res.iterations,
        total_iterations,
        start,
        status,
        merit: res.merit,
        primal_residual: res.primal_residual,
        dual_residual: res.dual_residual,
        solve_us: started.elapsed().as_secs_f64() * 1e6,
    }
}

/// The iterate is within [`SAME_BASIN`] of a solution already found.
fn same_basin(sqp: &SqpSolver, c: &Candidate) -> bool {
    close(sqp, &c.2, &c.3)
}

/// The iterate is within [`SAME_BASIN`] of the plan `xs`, `us`.
fn close(sqp: &SqpSolver, xs: &[Vector3<f64>], us: &[Vector2<f64>]) -> bool {
    let dx = sqp.states().iter().zip(xs).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
    let du = sqp.inputs().iter().zip(us).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
    dx.max(du) < SAME_BASIN
}

/// Handles one input line end to end.
pub fn handle_line(line: &str) -> OcpLine {
    match parse_request(line) {
        Ok(req) => OcpLine::Solved(solve_request(&req)),
        Err(e) => OcpLine::Error { error: e.to_string() },
    }
}
