//! Gauss–Newton SQP for the multiple-shooting OCP, each QP solved by Clarabel.
//!
//! * **One solver for the run.** The first QP creates a `DefaultSolver`; later
//!   QPs only overwrite its data with `update_P/A/q/b` on the fixed pattern
//!   built in [`SqpSolver::new`]. Presolve is off (updates demand it), verbose off.
//! * **Phases.** [`SqpSolver::prepare`] linearises the dynamics and the cost
//!   around the current iterate (it does not need the measured state);
//!   [`SqpSolver::feedback`] embeds the initial state and solves the QP.
//! * **Warm start.** [`SqpSolver::shift`] moves the previous solution one
//!   interval forward (drop stage 0, repeat the last input, simulate the last
//!   state), as acados' SHIFT and ACADO's shifting strategy 1 do.
//! * **Modes.** Real-time iteration: one QP per call. Converged: iterate until
//!   the step's ∞-norm is below a tolerance, capped in iterations.
//! * **Status** is always returned; a failed QP leaves the iterate untouched.

use crate::geometry::Twist;
use crate::model::{rk4_step_with_jacobians, StepJacobians};
use crate::ocp::pattern::Pattern;
use crate::ocp::problem::{OcpData, OcpStructure, StateBox};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use nalgebra::{Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// How many QPs a call solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SqpMode {
    /// One QP per call (SQP-RTI).
    RealTimeIteration,
    /// Iterate to `step_tolerance`, at most `max_iterations` QPs.
    Converged,
}

/// Clarabel settings used for every QP. Defaults are tuned for this problem
/// size; see `nmpc-solvers.md` for the measurements behind them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpSettings {
    /// Interior-point iteration cap. Default 50.
    pub max_iter: u32,
    /// Absolute and relative duality-gap tolerance. Default 1e-9.
    pub tol_gap: f64,
    /// Feasibility tolerance. Default 1e-9.
    pub tol_feas: f64,
    /// Ruiz equilibration (computed once at setup, reused by updates). Default true.
    pub equilibrate: bool,
    /// Iterative refinement of the KKT solves. Default true.
    pub iterative_refinement: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol_gap: 1e-9,
            tol_feas: 1e-9,
            equilibrate: true,
            iterative_refinement: true,
        }
    }
}

impl QpSettings {
    fn clarabel(&self) -> DefaultSettings<f64> {
        DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_iter: self.max_iter,
            tol_gap_abs: self.tol_gap,
            tol_gap_rel: self.tol_gap,
            tol_feas: self.tol_feas,
            equilibrate_enable: self.equilibrate,
            iterative_refinement_enable: self.iterative_refinement,
            ..DefaultSettings::default()
        }
    }
}

/// SQP settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SqpSettings {
    /// Default: converged.
    pub mode: SqpMode,
    /// QP cap in converged mode. Default 20.
    pub max_iterations: u32,
    /// ∞-norm of the step below which the SQP has converged. Default 1e-8.
    pub step_tolerance: f64,
    pub qp: QpSettings,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            mode: SqpMode::Converged,
            max_iterations: 20,
            step_tolerance: 1e-8,
            qp: QpSettings::default(),
        }
    }
}

/// Outcome of one SQP call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SqpStatus {
    Converged,
    RealTimeIteration,
    MaxIterations,
    /// Clarabel did not return a solution (infeasible, numerical error, …).
    QpFailed,
    /// The QP returned NaN or ∞.
    NonFinite,
}

impl SqpStatus {
    pub fn is_success(&self) -> bool {
        matches!(
            self,
            Self::Converged | Self::RealTimeIteration | Self::MaxIterations
        )
    }
}

/// Summary of an SQP call; the iterate itself is read with [`SqpSolver::states`]
/// and [`SqpSolver::inputs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpResult {
    pub status: SqpStatus,
    /// The Clarabel status of the last QP.
    pub qp_status: SolverStatus,
    /// QPs solved.
    pub iterations: u32,
    /// Interior-point iterations, summed.
    pub qp_iterations: u32,
    /// OCP cost at the returned iterate (heading errors wrapped).
    pub cost: f64,
    /// ∞-norm of the last step.
    pub last_step: f64,
    /// Largest dynamics defect ‖q_{k+1} − F(q_k, u_k)‖∞ at the returned iterate.
    pub max_defect: f64,
}

/// The SQP solver: fixed pattern, persistent Clarabel solver, and iterate.
pub struct SqpSolver {
    structure: OcpStructure,
    settings: SqpSettings,
    p_pattern: Pattern,
    a_pattern: Pattern,
    m_eq: usize,
    m_ineq: usize,
    solver: Option<DefaultSolver<f64>>,
    xs: Vec<Vector3<f64>>,
    us: Vec<Vector2<f64>>,
    has_iterate: bool,
    lin: Vec<StepJacobians>,
    vals: Vec<f64>,
    p_nz: Vec<f64>,
    a_nz: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

/// Rows of a box: (component, is_upper) for every finite side.
fn box_rows(b: &Option<StateBox>) -> Vec<(usize, bool)> {
    let mut rows = Vec::new();
    if let Some(b) = b {
        for (i, c) in b.components().iter().enumerate() {
            if c.is_some() {
                rows.push((i, true));
                rows.push((i, false));
            }
        }
    }
    rows
}

impl SqpSolver {
    pub fn new(structure: OcpStructure, settings: SqpSettings) -> Self {
        assert!(structure.horizon >= 1, "horizon must be at least 1");
        let n = structure.horizon;
        let m_eq = 3 * (n + 1);
        let m_ineq = 4 * n
            + n * box_rows(&structure.state_box).len()
            + box_rows(&structure.terminal_box).len();
        let nv = structure.n_vars();
        let dummy = StepJacobians {
            next: Vector3::zeros(),
            a: Matrix3::zeros(),
            b: Matrix3x2::zeros(),
        };
        let mut s = Self {
            p_pattern: Pattern::new(0, 0, &[]),
            a_pattern: Pattern::new(0, 0, &[]),
            m_eq,
            m_ineq,
            solver: None,
            xs: vec![Vector3::zeros(); n + 1],
            us: vec![Vector2::zeros(); n],
            has_iterate: false,
            lin: vec![dummy; n],
            vals: Vec::new(),
            p_nz: Vec::new(),
            a_nz: Vec::new(),
            q: vec![0.0; nv],
            b: vec![0.0; m_eq + m_ineq],
            structure,
            settings,
        };
        let mut entries = Vec::new();
        s.emit_p(&mut |r, c, _| entries.push((r, c)), None);
        s.p_pattern = Pattern::new(nv, nv, &entries);
        entries.clear();
        s.emit_a(&mut |r, c, _| entries.push((r, c)));
        s.a_pattern = Pattern::new(m_eq + m_ineq, nv, &entries);
        s
    }

    pub fn structure(&self) -> &OcpStructure {
        &self.structure
    }

    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }

    /// Number of QP constraint rows (equalities, inequalities).
    pub fn rows(&self) -> (usize, usize) {
        (self.m_eq, self.m_ineq)
    }

    /// Planned states q_0..q_N.
    pub fn states(&self) -> &[Vector3<f64>] {
        &self.xs
    }

    /// Planned inputs u_0..u_{N−1}.
    pub fn inputs(&self) -> &[Vector2<f64>] {
        &self.us
    }

    pub fn has_iterate(&self) -> bool {
        self.has_iterate
    }

    /// Forgets the iterate (the Clarabel solver and its pattern are kept).
    pub fn reset(&mut self) {
        self.has_iterate = false;
    }

    /// Initial guess: the reference inputs, clipped to their bounds, simulated from x0.
    pub fn initialize(&mut self, data: &OcpData) {
        let n = self.structure.horizon;
        self.xs[0] = data.x0;
        for k in 0..n {
            let (lo, hi) = data.input_bounds[k];
            let u = data.input_ref[k].zip_zip_map(&lo, &hi, |u, l, h| u.clamp(l, h));
            self.us[k] = u;
            self.xs[k + 1] =
                rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), self.structure.dt)
                    .next;
        }
        self.has_iterate = true;
    }

    /// Shifts the iterate one interval forward for the next control step.
    pub fn shift(&mut self) {
        if !self.has_iterate {
            return;
        }
        let n = self.structure.horizon;
        self.xs.rotate_left(1);
        self.us.rotate_left(1);
        self.us[n - 1] = self.us[n.saturating_sub(2).min(n - 1)];
        let u = self.us[n - 1];
        self.xs[n] =
            rk4_step_with_jacobians(&self.xs[n - 1], &Twist::new(u[0], u[1]), self.structure.dt)
                .next;
    }

    /// Overwrites the iterate (e.g. to restore a fallback plan).
    pub fn set_iterate(&mut self, xs: &[Vector3<f64>], us: &[Vector2<f64>]) {
        self.xs.copy_from_slice(xs);
        self.us.copy_from_slice(us);
        self.has_iterate = true;
    }

    /// Solves the OCP for `data`: RTI (one QP) or to convergence.
    pub fn solve(&mut self, data: &OcpData) -> SqpResult {
        debug_assert_eq!(data.state_ref.len(), self.structure.horizon + 1);
        if !self.has_iterate {
            self.initialize(data);
        }
        let max_it = match self.settings.mode {
            SqpMode::RealTimeIteration => 1,
            SqpMode::Converged => self.settings.max_iterations.max(1),
        };
        let mut result = SqpResult {
            status: SqpStatus::MaxIterations,
            qp_status: SolverStatus::Unsolved,
            iterations: 0,
            qp_iterations: 0,
            cost: f64::NAN,
            last_step: f64::INFINITY,
            max_defect: f64::NAN,
        };
        for _ in 0..max_it {
            self.prepare(data);
            let (qp_status, qp_iters, step) = self.feedback(data);
            result.iterations += 1;
            result.qp_iterations += qp_iters;
            result.qp_status = qp_status;
            match step {
                Err(status) => {
                    result.status = status;
                    break;
                }
                Ok(step) => {
                    result.last_step = step;
                    if self.settings.mode == SqpMode::RealTimeIteration {
                        result.status = SqpStatus::RealTimeIteration;
                    } else if step <= self.settings.step_tolerance {
                        result.status = SqpStatus::Converged;
                        break;
                    }
                }
            }
        }
        result.cost = self.cost(data);
        result.max_defect = self.max_defect();
        result
    }

    /// Preparation phase: linearise dynamics and cost around the iterate and
    /// write P, q, A and the dynamics rows of b.
    pub fn prepare(&mut self, data: &OcpData) {
        let n = self.structure.horizon;
        let dt = self.structure.dt;
        for k in 0..n {
            let u = self.us[k];
            self.lin[k] = rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), dt);
        }
        // Cost model and gradient.
        let cost = self.structure.cost;
        let mut models = Vec::with_capacity(n + 1);
        for k in 0..n {
            let m = cost.stage(
                &self.xs[k],
                &self.us[k],
                &data.state_ref[k],
                &data.input_ref[k],
            );
            let (xi, ui) = (OcpStructure::x_index(k), OcpStructure::u_index(k));
            self.q[xi..xi + 3].copy_from_slice(m.gx.as_slice());
            self.q[ui..ui + 2].copy_from_slice(m.gu.as_slice());
            models.push(m);
        }
        let mt = cost.terminal(&self.xs[n], &data.state_ref[n]);
        let xi = OcpStructure::x_index(n);
        self.q[xi..xi + 3].copy_from_slice(mt.gx.as_slice());
        models.push(mt);

        let mut vals = std::mem::take(&mut self.vals);
        vals.clear();
        self.emit_p(&mut |_, _, v| vals.push(v), Some(&models));
        self.p_pattern.scatter(&vals, &mut self.p_nz);
        vals.clear();
        self.emit_a(&mut |_, _, v| vals.push(v));
        self.a_pattern.scatter(&vals, &mut self.a_nz);
        self.vals = vals;

        // b: dynamics defects and inequality margins.
        for k in 0..n {
            let d = self.lin[k].next - self.xs[k + 1];
            self.b[3 + 3 * k..6 + 3 * k].copy_from_slice(d.as_slice());
        }
        let mut r = self.m_eq;
        for k in 0..n {
            let (lo, hi) = data.input_bounds[k];
            for i in 0..2 {
                self.b[r] = hi[i] - self.us[k][i];
                self.b[r + 1] = self.us[k][i] - lo[i];
                r += 2;
            }
        }
        let path_rows = box_rows(&self.structure.state_box);
        for k in 1..=n {
            if path_rows.is_empty() {
                break;
            }
            let (lo, hi) = data.state_bounds[k - 1].vectors();
            for &(i, upper) in &path_rows {
                self.b[r] = if upper {
                    hi[i] - self.xs[k][i]
                } else {
                    self.xs[k][i] - lo[i]
                };
                r += 1;
            }
        }
        let term_rows = box_rows(&self.structure.terminal_box);
        if let Some(tb) = data.terminal_bound.filter(|_| !term_rows.is_empty()) {
            let (lo, hi) = tb.vectors();
            for &(i, upper) in &term_rows {
                self.b[r] = if upper {
                    hi[i] - self.xs[n][i]
                } else {
                    self.xs[n][i] - lo[i]
                };
                r += 1;
            }
        }
        debug_assert_eq!(r, self.m_eq + self.m_ineq);
    }

    /// Feedback phase: embed x0, solve the QP, take the full step.
    /// Returns Clarabel's status, its iterations, and the step's ∞-norm.
    fn feedback(&mut self, data: &OcpData) -> (SolverStatus, u32, Result<f64, SqpStatus>) {
        let d0 = data.x0 - self.xs[0];
        self.b[0..3].copy_from_slice(d0.as_slice());
        if !(self.b.iter().all(|v| v.is_finite())
            && self.q.iter().all(|v| v.is_finite())
            && self.a_nz.iter().all(|v| v.is_finite()))
        {
            return (SolverStatus::Unsolved, 0, Err(SqpStatus::NonFinite));
        }
        let solver = match self.solver.as_mut() {
            Some(s) => {
                let ok = s.update_P(&self.p_nz).is_ok()
                    && s.update_A(&self.a_nz).is_ok()
                    && s.update_q(&self.q).is_ok()
                    && s.update_b(&self.b).is_ok();
                if !ok {
                    return (SolverStatus::Unsolved, 0, Err(SqpStatus::QpFailed));
                }
                s
            }
            None => {
                let p: CscMatrix<f64> = self.p_pattern.matrix(self.p_nz.clone());
                let a: CscMatrix<f64> = self.a_pattern.matrix(self.a_nz.clone());
                let cones: [SupportedConeT<f64>; 2] =
                    [ZeroConeT(self.m_eq), NonnegativeConeT(self.m_ineq)];
                match DefaultSolver::new(
                    &p,
                    &self.q,
                    &a,
                    &self.b,
                    &cones,
                    self.settings.qp.clarabel(),
                ) {
                    Ok(s) => self.solver.insert(s),
                    Err(_) => return (SolverStatus::Unsolved, 0, Err(SqpStatus::QpFailed)),
                }
            }
        };
        solver.solve();
        let sol = &solver.solution;
        let status = sol.status;
        let iters = sol.iterations;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return (status, iters, Err(SqpStatus::QpFailed));
        }
        if !sol.x.iter().all(|v| v.is_finite()) {
            return (status, iters, Err(SqpStatus::NonFinite));
        }
        let mut step: f64 = 0.0;
        let n = self.structure.horizon;
        for k in 0..=n {
            let xi = OcpStructure::x_index(k);
            let dx = Vector3::new(sol.x[xi], sol.x[xi + 1], sol.x[xi + 2]);
            self.xs[k] += dx;
            step = step.max(dx.amax());
            if k < n {
                let ui = OcpStructure::u_index(k);
                let du = Vector2::new(sol.x[ui], sol.x[ui + 1]);
                self.us[k] += du;
                step = step.max(du.amax());
            }
        }
        (status, iters, Ok(step))
    }

    /// The OCP cost at the current iterate.
    pub fn cost(&self, data: &OcpData) -> f64 {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        (0..n)
            .map(|k| {
                c.stage(
                    &self.xs[k],
                    &self.us[k],
                    &data.state_ref[k],
                    &data.input_ref[k],
                )
                .value
            })
            .sum::<f64>()
            + c.terminal(&self.xs[n], &data.state_ref[n]).value
    }

    /// Largest dynamics defect of the current iterate.
    pub fn max_defect(&self) -> f64 {
        (0..self.structure.horizon)
            .map(|k| {
                let u = self.us[k];
                let f = rk4_step_with_jacobians(
                    &self.xs[k],
                    &Twist::new(u[0], u[1]),
                    self.structure.dt,
                )
                .next;
                (f - self.xs[k + 1]).amax()
            })
            .fold(0.0, f64::max)
    }

    /// Emits P's upper-triangular entries in a fixed order. With `models`
    /// None, values are placeholders (pattern building).
    fn emit_p(
        &self,
        emit: &mut impl FnMut(usize, usize, f64),
        models: Option<&[crate::ocp::cost::StageModel]>,
    ) {
        let n = self.structure.horizon;
        let dense = self.structure.cost.dense_state_hessian();
        for k in 0..=n {
            let m = models.map(|m| m[k]).unwrap_or_default();
            let xi = OcpStructure::x_index(k);
            for c in 0..3 {
                if dense {
                    for r in 0..=c {
                        emit(xi + r, xi + c, m.hxx[(r, c)]);
                    }
                } else {
                    emit(xi + c, xi + c, m.hxx[(c, c)]);
                }
            }
            if k < n {
                let ui = OcpStructure::u_index(k);
                for i in 0..2 {
                    emit(ui + i, ui + i, m.huu[i]);
                }
            }
        }
    }

    /// Emits A's entries in a fixed order (rows: x0, dynamics, input box,
    /// path box, terminal box).
    fn emit_a(&self, emit: &mut impl FnMut(usize, usize, f64)) {
        let n = self.structure.horizon;
        for i in 0..3 {
            emit(i, i, 1.0);
        }
        for k in 0..n {
            let row = 3 + 3 * k;
            let (xi, ui, xn) = (
                OcpStructure::x_index(k),
                OcpStructure::u_index(k),
                OcpStructure::x_index(k + 1),
            );
            let l = &self.lin[k];
            for c in 0..3 {
                for r in 0..3 {
                    emit(row + r, xi + c, -l.a[(r, c)]);
                }
            }
            for c in 0..2 {
                for r in 0..3 {
                    emit(row + r, ui + c, -l.b[(r, c)]);
                }
            }
            for i in 0..3 {
                emit(row + i, xn + i, 1.0);
            }
        }
        let mut r = self.m_eq;
        for k in 0..n {
            let ui = OcpStructure::u_index(k);
            for i in 0..2 {
                emit(r, ui + i, 1.0);
                emit(r + 1, ui + i, -1.0);
                r += 2;
            }
        }
        let path_rows = box_rows(&self.structure.state_box);
        for k in 1..=n {
            for &(i, upper) in &path_rows {
                emit(
                    r,
                    OcpStructure::x_index(k) + i,
                    if upper { 1.0 } else { -1.0 },
                );
                r += 1;
            }
        }
        for &(i, upper) in &box_rows(&self.structure.terminal_box) {
            emit(
                r,
                OcpStructure::x_index(n) + i,
                if upper { 1.0 } else { -1.0 },
            );
            r += 1;
        }
    }
}
