//! Nonlinear MPC, Section 4.5: the OCP of Eqs. (32)–(33) on the unicycle,
//! solved by the SQP of [`crate::ocp::sqp`].
//!
//! [`MpcCore`] is the part every optimal controller shares (NMPC, and the
//! nominal and ancillary problems of TBNMPC and MPSMC): warm start by shift,
//! solve, and the failure policy. When a QP fails or returns non-finite
//! numbers, the shifted previous plan is kept and its first input applied
//! (`FallbackPlan`); after `max_failures` consecutive failures the command is
//! zero (`SafeStop`) until a solve succeeds again.

use crate::control::check::{self, ParamError};
use crate::control::pd::validate_limits;
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Diagnostics, Limits};
use crate::geometry::{Pose, Twist};
use crate::ocp::{OcpData, OcpStructure, SqpMode, SqpResult, SqpSettings, SqpSolver, SqpStatus, StageCost, StateBox, TrackingCost};
use crate::reference::ReferenceWindow;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Diagonal tracking weights Q, R and terminal P (P = Q when omitted).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// Q = diag[q_x, q_y, q_θ]. Always present in stored parameters; an
    /// override may give `q` or `r` alone, the other keeping its default
    /// (`ControllerParams::from_json` merges key by key), hence not
    /// required in the schema.
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub q: [f64; 3],
    /// R = diag[r_v, r_ω]; see `q`.
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub r: [f64; 2],
    #[serde(default)]
    pub p: Option<[f64; 3]>,
}

impl Weights {
    pub fn new(q: [f64; 3], r: [f64; 2]) -> Self {
        Self { q, r, p: None }
    }

    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        check::positive_definite(&format!("{prefix}q"), &self.q)?;
        check::positive_definite(&format!("{prefix}r"), &self.r)?;
        if let Some(p) = &self.p {
            check::positive_definite(&format!("{prefix}p"), p)?;
        }
        Ok(())
    }

    pub fn cost(&self) -> StageCost {
        StageCost::Tracking(TrackingCost { q: Vector3::from(self.q), r: Vector2::from(self.r), p: Vector3::from(self.p.unwrap_or(self.q)) })
    }
}

/// Validates a state box: finite, ordered intervals.
pub(crate) fn validate_box(name: &str, b: &Option<StateBox>) -> Result<(), ParamError> {
    if let Some(b) = b {
        for (c, iv) in ["x", "y", "theta"].iter().zip(b.components()) {
            if let Some([lo, hi]) = iv {
                let n = format!("{name}.{c}");
                check::finite(&n, lo)?;
                check::finite(&n, hi)?;
                if lo > hi {
                    return Err(ParamError::Invalid { name: n, message: format!("lower bound {lo} exceeds upper bound {hi}") });
                }
            }
        }
    }
    Ok(())
}

/// Validates the horizon, period and solver settings every MPC shares.
pub(crate) fn validate_common(horizon: usize, dt: f64, limits: &Limits, solver: &SqpSettings) -> Result<(), ParamError> {
    check::horizon("horizon", horizon)?;
    check::period("dt", dt)?;
    validate_limits(limits)?;
    if solver.max_iterations == 0 {
        return Err(ParamError::ZeroHorizon { name: "solver.max_iterations".into(), value: 0 });
    }
    check::positive("solver.step_tolerance", solver.step_tolerance)?;
    check::positive("solver.polish_tolerance", solver.polish_tolerance)?;
    check::positive("solver.qp.tol_gap", solver.qp.tol_gap)?;
    check::positive("solver.qp.tol_feas", solver.qp.tol_feas)
}

/// NMPC parameters, Table 1 (T = 0.2 s, N = 10).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcParams {
    /// N = 10.
    pub horizon: usize,
    /// T = 0.2 s.
    pub dt: f64,
    /// Q = diag[1, 1, 1.3], R = diag[0.5, 0.5], P = Q.
    pub weights: Weights,
    pub limits: Limits,
    /// Optional state box Q on q_1..q_N (Eq. 33).
    pub state_box: Option<StateBox>,
    /// Optional terminal box Q_f on q_N (Eq. 33).
    pub terminal_box: Option<StateBox>,
    pub solver: SqpSettings,
    /// Consecutive failures before a safe stop. Default 3.
    pub max_failures: u32,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for NmpcParams {
    fn default() -> Self {
        Self {
            variant: crate::control::variant::Variant::Improved,
            horizon: 10,
            dt: 0.2,
            weights: Weights::new([1.0, 1.0, 1.3], [0.5, 0.5]),
            limits: Limits::default(),
            state_box: None,
            terminal_box: None,
            solver: SqpSettings::default(),
            max_failures: 3,
        }
    }
}

impl NmpcParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        validate_common(self.horizon, self.dt, &self.limits, &self.solver)?;
        self.weights.validate("weights.")?;
        validate_box("state_box", &self.state_box)?;
        validate_box("terminal_box", &self.terminal_box)
    }
}

/// Reference states (N+1, headings unwrapped next to `theta`) and inputs (N)
/// from a window.
pub fn references_from_window(w: &ReferenceWindow, n: usize, theta: f64) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
    let w = w.unwrapped_near(theta);
    let xs = w.samples[..=n].iter().map(|s| Vector3::new(s.x, s.y, s.theta)).collect();
    let us = w.samples[..n].iter().map(|s| Vector2::new(s.v, s.omega)).collect();
    (xs, us)
}

/// How one MPC solve ended, after the failure policy.
#[derive(Debug, Clone, Copy)]
pub struct CoreOutcome {
    pub status: ControlStatus,
    pub result: SqpResult,
    /// The first input of the plan in force.
    pub u0: Vector2<f64>,
}

/// An [`MpcCore`]'s state between solves ([`MpcCore::checkpoint`]).
#[derive(Debug, Clone)]
pub struct CoreMemory {
    sqp: crate::ocp::SqpMemory,
    shifted: bool,
    failures: u32,
    backup_x: Vec<Vector3<f64>>,
    backup_u: Vec<Vector2<f64>>,
}

/// Shared MPC machinery: shift, solve, fall back.
pub struct MpcCore {
    pub sqp: SqpSolver,
    /// The plan was shifted (and backed up) ahead, by [`MpcCore::prepare`].
    shifted: bool,
    failures: u32,
    max_failures: u32,
    backup_x: Vec<Vector3<f64>>,
    backup_u: Vec<Vector2<f64>>,
}

impl MpcCore {
    pub fn new(structure: OcpStructure, settings: SqpSettings, max_failures: u32) -> Self {
        let n = structure.horizon;
        Self {
            sqp: SqpSolver::new(structure, settings),
            shifted: false,
            failures: 0,
            max_failures: max_failures.max(1),
            backup_x: vec![Vector3::zeros(); n + 1],
            backup_u: vec![Vector2::zeros(); n],
        }
    }

    pub fn failures(&self) -> u32 {
        self.failures
    }

    pub fn reset(&mut self) {
        self.sqp.reset();
        self.shifted = false;
        self.failures = 0;
    }

    /// Shifts the plan and backs it up (once per control step).
    fn shift(&mut self) {
        if self.shifted {
            return;
        }
        if self.sqp.has_iterate() {
            self.sqp.shift();
            self.backup_x.copy_from_slice(self.sqp.states());
            self.backup_u.copy_from_slice(self.sqp.inputs());
        }
        self.shifted = true;
    }

    /// The preparation phase of the next step, between control ticks: shift
    /// the plan, then linearise it for `data`'s references (its initial
    /// state is the shifted plan's, a prediction).
    pub fn prepare(&mut self, data: &OcpData) {
        if !self.sqp.has_iterate() {
            return;
        }
        self.shift();
        self.sqp.prepare_for(data);
    }

    /// Everything the next solve depends on, saved before a solve done ahead.
    pub fn checkpoint(&self) -> CoreMemory {
        CoreMemory { sqp: self.sqp.memory(), shifted: self.shifted, failures: self.failures, backup_x: self.backup_x.clone(), backup_u: self.backup_u.clone() }
    }

    /// Back to a checkpoint: the next solve is the one it would have been.
    pub fn restore(&mut self, m: &CoreMemory) {
        self.sqp.restore(&m.sqp);
        self.shifted = m.shifted;
        self.failures = m.failures;
        self.backup_x.copy_from_slice(&m.backup_x);
        self.backup_u.copy_from_slice(&m.backup_u);
    }

    /// Shifts the plan (once per step) and returns its first state: where
    /// the next step will likely start.
    pub fn shift_and_predict(&mut self) -> Option<Vector3<f64>> {
        if !self.sqp.has_iterate() {
            return None;
        }
        self.shift();
        Some(self.sqp.states()[0])
    }

    /// Shifts the previous plan (unless prepared), solves, and applies the
    /// failure policy.
    pub fn solve(&mut self, data: &OcpData) -> CoreOutcome {
        let had_plan = self.sqp.has_iterate();
        self.shift();
        self.shifted = false;
        let result = self.sqp.solve(data);
        if result.status.is_success() {
            self.failures = 0;
            let status = match result.status {
                SqpStatus::Converged => ControlStatus::Converged,
                SqpStatus::RealTimeIteration => ControlStatus::RealTimeIteration,
                _ => ControlStatus::MaxIterations,
            };
            return CoreOutcome { status, result, u0: self.sqp.inputs()[0] };
        }
        self.failures += 1;
        if had_plan && self.failures < self.max_failures {
            self.sqp.set_iterate(&self.backup_x, &self.backup_u);
            CoreOutcome { status: ControlStatus::FallbackPlan, result, u0: self.backup_u[0] }
        } else {
            self.sqp.reset();
            CoreOutcome { status: ControlStatus::SafeStop, result, u0: Vector2::zeros() }
        }
    }
}

/// Merges solver outcomes into diagnostics for the controller's output.
pub(crate) fn diagnostics_from(outcomes: &[&CoreOutcome], started: Instant, failures: u32) -> Diagnostics {
    let status = outcomes.iter().map(|o| o.status).find(|s| !s.is_nominal()).unwrap_or_else(|| outcomes.last().map(|o| o.status).unwrap_or(ControlStatus::Ok));
    let last = outcomes.last().map(|o| o.result.cost).filter(|c| c.is_finite());
    Diagnostics {
        status,
        iterations: outcomes.iter().map(|o| o.result.iterations).sum(),
        qp_iterations: outcomes.iter().map(|o| o.result.qp_iterations).sum(),
        solve_time_us: started.elapsed().as_secs_f64() * 1e6,
        cost: last,
        nominal: None,
        reinitialised: false,
        consecutive_failures: failures,
        surfaces: None,
        convergence: outcomes.last().map(|o| crate::control::Convergence {
            merit: o.result.merit,
            primal_residual: o.result.primal_residual,
            dual_residual: o.result.dual_residual,
        }),
    }
}

/// The NMPC controller.
pub struct Nmpc {
    p: NmpcParams,
    core: MpcCore,
}

impl Nmpc {
    pub fn new(p: NmpcParams) -> Self {
        let structure = OcpStructure { horizon: p.horizon, dt: p.dt, cost: p.weights.cost(), state_box: p.state_box, terminal_box: p.terminal_box };
        let core = MpcCore::new(structure, p.solver, p.max_failures);
        Self { p, core }
    }

    /// Solver mode in use.
    pub fn mode(&self) -> SqpMode {
        self.p.solver.mode
    }

    /// The current plan (states, inputs).
    pub fn plan(&self) -> (&[Vector3<f64>], &[Vector2<f64>]) {
        (self.core.sqp.states(), self.core.sqp.inputs())
    }
}

impl Controller for Nmpc {
    fn name(&self) -> &'static str {
        "nmpc"
    }

    fn step(&mut self, _t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        let started = Instant::now();
        if !inputs_valid(state, reference, self.p.horizon + 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let n = self.p.horizon;
        let (xr, ur) = references_from_window(reference, n, state.theta);
        let x0 = Vector3::new(state.x, state.y, state.theta);
        let u_max = Vector2::new(self.p.limits.v_max, self.p.limits.w_max);
        let data = OcpData::new(self.core.sqp.structure(), x0, xr, ur, u_max);
        let out = self.core.solve(&data);
        let command = self.p.limits.enforce(Twist::new(out.u0[0], out.u0[1]));
        ControlOutput { command, diagnostics: diagnostics_from(&[&out], started, self.core.failures()) }
    }

    fn prepare(&mut self, next_reference: &ReferenceWindow) {
        let n = self.p.horizon;
        if !(next_reference.samples.len() > n && next_reference.is_finite()) {
            return;
        }
        let Some(x0) = self.core.shift_and_predict() else { return };
        // The same unwrap as the step's will make, from the predicted heading.
        let (xr, ur) = references_from_window(next_reference, n, x0[2]);
        let u_max = Vector2::new(self.p.limits.v_max, self.p.limits.w_max);
        let data = OcpData::new(self.core.sqp.structure(), x0, xr, ur, u_max);
        self.core.prepare(&data);
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
