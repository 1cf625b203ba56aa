//! The SQP for the multiple-shooting OCP, each QP solved by Clarabel,
//! assembled from parts as acados assembles its NLP solver:
//!
//! | part | file |
//! |---|---|
//! | settings and what a solve reports | `ocp/settings.rs` |
//! | the driver: iterate, warm start, preparation and feedback, the step | this file |
//! | QP formulation: the condensed QP, Gauss–Newton or exact Hessian | [`condensed`] |
//! | QP data in Clarabel's form for both formulations, fixed patterns | [`qp_data`] |
//! | QP solver: the Clarabel backend | [`backend`] |
//! | active-set solves: hot start, box QP and polish, KKT-verified | [`active_set`] |
//! | QP solver for input bounds only: primal–dual active set | `ocp/box_qp.rs` |
//! | globalization: multipliers, merit line search, residuals | [`merit`] |
//! | second-order model of the dynamics | `ocp/newton.rs` |
//!
//! * **One solver for the run.** The first QP creates a `DefaultSolver`; later
//!   QPs only overwrite its data with `update_P/A/q/b` on the fixed pattern
//!   built before the first QP that reaches Clarabel. Presolve is off (updates demand it), verbose off.
//! * **Phases.** [`SqpSolver::prepare`] linearises the dynamics and the cost
//!   around the current iterate (it does not need the measured state);
//!   [`SqpSolver::feedback`] embeds the initial state and solves the QP.
//! * **Warm start.** [`SqpSolver::shift`] moves the previous solution one
//!   interval forward (drop stage 0, repeat the last input, simulate the last
//!   state), as acados' SHIFT and ACADO's shifting strategy 1 do; a cold
//!   problem starts from one of [`ColdStart`]'s guesses.
//! * **Modes.** Real-time iteration: one QP per call, full steps. Converged:
//!   iterate until the QP step's ∞-norm is below a tolerance, capped in
//!   iterations, each step globalized by the merit line search.
//! * **Status** is always returned; a failed QP leaves the iterate untouched.

use crate::geometry::Twist;
use crate::model::{rk4_step_with_jacobians, StepJacobians};
use crate::ocp::cost::StageModel;
use crate::ocp::newton::{dynamics_curvature, Matrix5};
use crate::ocp::pattern::Pattern;
use crate::ocp::problem::{OcpData, OcpStructure, StateBox};
pub use crate::ocp::settings::{ColdStart, Globalization, Hessian, QpForm, QpSettings, SqpMode, SqpResult, SqpSettings, SqpStatus};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT, ZeroConeT};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x2, Vector2, Vector3};

mod active_set;
mod backend;
mod condensed;
mod merit;
mod qp_data;

/// The model's dimensions: state (x, y, θ) and input (v, ω).
const NX: usize = OcpStructure::NX;
const NU: usize = OcpStructure::NU;

/// Who answered a QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Answer {
    Clarabel,
    /// Clarabel, then its verified polished step.
    Polished,
    /// Clarabel twice (the loose solve's active set did not verify), then
    /// the tight solve, polished when that verifies.
    Retried,
    /// The active-set hot start, without Clarabel.
    ActiveSet,
    /// The box-QP solver (`ocp::box_qp`), without Clarabel.
    BoxQp,
}

/// A problem's reference states and inputs.
type References = (Vec<Vector3<f64>>, Vec<Vector2<f64>>);

/// What one solve hands on to the next: the iterate, its multipliers and
/// the active set. [`SqpSolver::memory`] saves it before a solve done ahead
/// of its step; [`SqpSolver::restore`] puts it back when that step does not
/// come as prepared, so the step solves exactly as if nothing had been done.
#[derive(Debug, Clone)]
pub struct SqpMemory {
    xs: Vec<Vector3<f64>>,
    us: Vec<Vector2<f64>>,
    lambdas: Vec<Vector3<f64>>,
    active: Option<Vec<usize>>,
    has_iterate: bool,
    has_multipliers: bool,
}

/// The SQP solver: fixed pattern, persistent Clarabel solver, and iterate.
pub struct SqpSolver {
    structure: OcpStructure,
    settings: SqpSettings,
    p_pattern: Pattern,
    a_pattern: Pattern,
    patterns_built: bool,
    /// Equality rows (0 in the condensed form).
    m_eq: usize,
    m_ineq: usize,
    n_qp: usize,
    path_rows: Vec<(usize, bool)>,
    term_rows: Vec<(usize, bool)>,
    solver: Option<DefaultSolver<f64>>,
    /// Inequality rows at their bound in the last QP solution (condensed form).
    active: Option<Vec<usize>>,
    xs: Vec<Vector3<f64>>,
    us: Vec<Vector2<f64>>,
    has_iterate: bool,
    lin: Vec<StepJacobians>,
    models: Vec<StageModel>,
    /// Dynamics defects d_{k+1} = F(q̄_k, ū_k) − q̄_{k+1}.
    defects: Vec<Vector3<f64>>,
    /// The QP's step, before the line search scales it.
    dxs: Vec<Vector3<f64>>,
    dus: Vec<Vector2<f64>>,
    /// Multipliers of the dynamics: `lambdas[k]` belongs to q_k's constraint
    /// (k = 0: the initial state), in the halved cost's units.
    lambdas: Vec<Vector3<f64>>,
    has_multipliers: bool,
    /// Exact-Hessian stage blocks over (q_k, u_k), projected.
    blocks: Vec<Matrix5>,
    /// The merit's penalty weight (halved units), raised as needed within a solve.
    penalty: f64,
    /// The last step's line-search factor.
    last_alpha: f64,
    /// The references the iterate was prepared for ([`SqpSolver::prepare_for`]).
    prepared_for: Option<References>,
    /// Condensing: Δq_k = S_k Δu + c_k, S stacked as 3(N+1) × 2N.
    sens: DMatrix<f64>,
    offsets: Vec<Vector3<f64>>,
    hess: DMatrix<f64>,
    /// With the exact Hessian: `hess` made positive definite, for Clarabel
    /// (the active-set solve and the polish use `hess` itself).
    hess_qp: DMatrix<f64>,
    grad_qp: DVector<f64>,
    /// The QP Clarabel sees is the exact model (else Gauss–Newton's).
    qp_is_exact: bool,
    /// `qp_is_exact` and Clarabel's model are decided for the current QP.
    qp_model_chosen: bool,
    /// The last step came from the exact model.
    step_is_exact: bool,
    grad: DVector<f64>,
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

/// Inequality margin `hi − v` for an upper row, `v − lo` for a lower one.
fn margin(upper: bool, v: f64, lo: f64, hi: f64) -> f64 {
    if upper {
        hi - v
    } else {
        v - lo
    }
}

impl SqpSolver {
    pub fn new(structure: OcpStructure, settings: SqpSettings) -> Self {
        assert!(structure.horizon >= 1, "horizon must be at least 1");
        let n = structure.horizon;
        let path_rows = box_rows(&structure.state_box);
        let term_rows = box_rows(&structure.terminal_box);
        let (m_eq, n_qp) = match settings.qp_form {
            QpForm::Sparse => (NX * (n + 1), structure.n_vars()),
            QpForm::Condensed => (0, NU * n),
        };
        let m_ineq = 2 * NU * n + n * path_rows.len() + term_rows.len();
        let dummy = StepJacobians { next: Vector3::zeros(), a: Matrix3::zeros(), b: Matrix3x2::zeros() };
        let mut s = Self {
            p_pattern: Pattern::new(0, 0, &[]),
            a_pattern: Pattern::new(0, 0, &[]),
            patterns_built: false,
            m_eq,
            m_ineq,
            n_qp,
            path_rows,
            term_rows,
            solver: None,
            active: None,
            xs: vec![Vector3::zeros(); n + 1],
            us: vec![Vector2::zeros(); n],
            has_iterate: false,
            lin: vec![dummy; n],
            models: vec![StageModel::default(); n + 1],
            defects: vec![Vector3::zeros(); n],
            dxs: vec![Vector3::zeros(); n + 1],
            dus: vec![Vector2::zeros(); n],
            lambdas: vec![Vector3::zeros(); n + 1],
            has_multipliers: false,
            blocks: vec![Matrix5::zeros(); n],
            penalty: 0.0,
            last_alpha: 1.0,
            prepared_for: None,
            sens: DMatrix::zeros(NX * (n + 1), NU * n),
            offsets: vec![Vector3::zeros(); n + 1],
            hess: DMatrix::zeros(NU * n, NU * n),
            hess_qp: DMatrix::zeros(NU * n, NU * n),
            grad_qp: DVector::zeros(NU * n),
            qp_is_exact: false,
            qp_model_chosen: false,
            step_is_exact: false,
            grad: DVector::zeros(NU * n),
            vals: Vec::new(),
            p_nz: Vec::new(),
            a_nz: Vec::new(),
            q: vec![0.0; n_qp],
            b: vec![0.0; m_eq + m_ineq],
            structure,
            settings,
        };
        if s.settings.qp_form == QpForm::Sparse {
            s.build_patterns();
        }
        s
    }

    /// Clarabel's fixed CSC patterns of P and A, built once, when the first
    /// QP reaches Clarabel (a condensed problem the box-QP solver answers
    /// throughout never needs them).
    fn build_patterns(&mut self) {
        if self.patterns_built {
            return;
        }
        let mut entries = Vec::new();
        self.emit_p(&mut |r, c, _| entries.push((r, c)));
        self.p_pattern = Pattern::new(self.n_qp, self.n_qp, &entries);
        entries.clear();
        self.emit_a(&mut |r, c, _| entries.push((r, c)));
        self.a_pattern = Pattern::new(self.m_eq + self.m_ineq, self.n_qp, &entries);
        self.patterns_built = true;
    }

    pub fn structure(&self) -> &OcpStructure {
        &self.structure
    }

    pub fn settings(&self) -> &SqpSettings {
        &self.settings
    }

    /// Changes the converged mode's iteration cap, e.g. to run a solve in
    /// segments and look at the iterate in between (the multi-start does).
    pub fn set_max_iterations(&mut self, max_iterations: u32) {
        self.settings.max_iterations = max_iterations;
    }

    /// QP size: (variables, equality rows, inequality rows).
    pub fn qp_size(&self) -> (usize, usize, usize) {
        (self.n_qp, self.m_eq, self.m_ineq)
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
        self.has_multipliers = false;
        self.prepared_for = None;
    }

    /// Initial guess: the reference inputs, clipped to their bounds, simulated from x0.
    pub fn initialize(&mut self, data: &OcpData) {
        self.initialize_with(data, ColdStart::ReferenceRollout);
    }

    /// A cold initial guess of the given kind.
    pub fn initialize_with(&mut self, data: &OcpData, start: ColdStart) {
        let n = self.structure.horizon;
        let clip = |k: usize, u: Vector2<f64>| {
            let (lo, hi) = data.input_bounds[k];
            u.zip_zip_map(&lo, &hi, |u, l, h| u.clamp(l, h))
        };
        self.xs[0] = data.x0;
        for k in 0..n {
            let (_, hi) = data.input_bounds[k];
            let u = match start {
                ColdStart::ReferenceRollout | ColdStart::ReferenceStates => data.input_ref[k],
                ColdStart::Standstill => Vector2::zeros(),
                ColdStart::Turn(sign) if k < n / 2 => Vector2::new(0.3 * hi[0], f64::from(sign) * hi[1]),
                ColdStart::Turn(_) => data.input_ref[k],
            };
            self.us[k] = clip(k, u);
            self.xs[k + 1] = match start {
                ColdStart::ReferenceStates => data.state_ref[k + 1],
                _ => rk4_step_with_jacobians(&self.xs[k], &Twist::new(self.us[k][0], self.us[k][1]), self.structure.dt).next,
            };
        }
        self.has_iterate = true;
        self.has_multipliers = false;
        self.prepared_for = None;
        self.penalty = 0.0;
    }

    /// Shifts the iterate one interval forward for the next control step.
    pub fn shift(&mut self) {
        if !self.has_iterate {
            return;
        }
        let n = self.structure.horizon;
        self.prepared_for = None;
        self.xs.rotate_left(1);
        self.us.rotate_left(1);
        self.lambdas.rotate_left(1);
        self.lambdas[n] = self.lambdas[n - 1];
        self.us[n - 1] = self.us[n.saturating_sub(2)];
        let u = self.us[n - 1];
        self.xs[n] = rk4_step_with_jacobians(&self.xs[n - 1], &Twist::new(u[0], u[1]), self.structure.dt).next;
        // The active set moves with the plan: stage k+1's rows become stage
        // k's, and the repeated last stage repeats its rows. Rows: 4 input
        // bounds per stage, then `path_rows` per state q_1..q_N, then the
        // terminal box's rows, which stay.
        if let Some(old) = self.active.take() {
            // Two bound rows (upper, lower) per input.
            let stage_rows = 2 * NU;
            let (bounds, p) = (stage_rows * n, self.path_rows.len());
            let mut shifted = Vec::with_capacity(old.len() + stage_rows + p);
            for &r in &old {
                if r < bounds {
                    // Input bounds of stage r / stage_rows.
                    if r >= stage_rows {
                        shifted.push(r - stage_rows);
                    }
                    if r / stage_rows == n - 1 {
                        shifted.push(r);
                    }
                } else if r < bounds + n * p {
                    // Path rows of q_{j+1}, j = (r − bounds) / p.
                    let j = (r - bounds) / p;
                    if j >= 1 {
                        shifted.push(r - p);
                    }
                    if j == n - 1 {
                        shifted.push(r);
                    }
                } else {
                    shifted.push(r);
                }
            }
            shifted.sort_unstable();
            shifted.dedup();
            self.active = Some(shifted);
        }
    }

    /// The memory the next solve starts from.
    pub fn memory(&self) -> SqpMemory {
        SqpMemory {
            xs: self.xs.clone(),
            us: self.us.clone(),
            lambdas: self.lambdas.clone(),
            active: self.active.clone(),
            has_iterate: self.has_iterate,
            has_multipliers: self.has_multipliers,
        }
    }

    /// Puts back a saved memory (and forgets any preparation).
    pub fn restore(&mut self, m: &SqpMemory) {
        self.xs.copy_from_slice(&m.xs);
        self.us.copy_from_slice(&m.us);
        self.lambdas.copy_from_slice(&m.lambdas);
        self.active.clone_from(&m.active);
        self.has_iterate = m.has_iterate;
        self.has_multipliers = m.has_multipliers;
        self.prepared_for = None;
    }

    /// Overwrites the iterate (e.g. to restore a fallback plan).
    pub fn set_iterate(&mut self, xs: &[Vector3<f64>], us: &[Vector2<f64>]) {
        self.xs.copy_from_slice(xs);
        self.us.copy_from_slice(us);
        self.has_iterate = true;
        self.has_multipliers = false;
        self.prepared_for = None;
    }

    /// Solves the OCP for `data`: RTI (one QP) or to convergence, and
    /// reports the cost, merit and residuals at the returned iterate.
    pub fn solve(&mut self, data: &OcpData) -> SqpResult {
        self.penalty = 0.0;
        let mut result = self.iterate(data);
        self.report(data, &mut result);
        result
    }

    /// [`Self::solve`] without the end-of-solve report (cost, merit and
    /// residuals stay NaN) and keeping the merit's penalty weight from the
    /// previous call: a solve run in segments of a few iterations, with
    /// [`Self::set_max_iterations`], as the multi-start does, then
    /// [`Self::report`]ed once.
    pub fn iterate(&mut self, data: &OcpData) -> SqpResult {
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
            active_set_qps: 0,
            box_qps: 0,
            polished_qps: 0,
            retried_qps: 0,
            merit: f64::NAN,
            primal_residual: f64::NAN,
            dual_residual: f64::NAN,
            backtracked_steps: 0,
        };
        let hot = self.settings.mode == SqpMode::Converged && self.settings.active_set_hot_start;
        let hot_first = self.settings.hot_start_first_qp;
        // A preparation done ahead for these references stands for the first one.
        let prepared = self.prepared_for.take().is_some_and(|(xr, ur)| xr == data.state_ref && ur == data.input_ref);
        for it in 0..max_it {
            if !(prepared && it == 0) {
                self.prepare(data);
            }
            let ((qp_status, qp_iters, step), how) = self.feedback_with(data, (hot && it > 0) || (hot_first && it == 0));
            result.backtracked_steps += u32::from(self.last_alpha < 1.0);

            result.active_set_qps += u32::from(how == Answer::ActiveSet);
            result.box_qps += u32::from(how == Answer::BoxQp);
            result.polished_qps += u32::from(how == Answer::Polished);
            result.retried_qps += u32::from(how == Answer::Retried);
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
        result
    }

    /// Fills `result`'s cost, largest defect, residuals and merit at the
    /// current iterate, in one RK4 pass.
    pub fn report(&self, data: &OcpData, result: &mut SqpResult) {
        result.cost = self.cost(data);
        let r = self.residuals(data);
        result.max_defect = r.max_defect;
        result.primal_residual = r.primal;
        result.dual_residual = r.dual;
        result.merit = result.cost + 2.0 * self.penalty * r.infeasibility;
    }

    /// The preparation phase done ahead, between control ticks (acados' RTI
    /// preparation): linearises around the (already shifted) iterate for
    /// `data`'s references, so that the next [`SqpSolver::solve`] with the
    /// same references starts with the feedback phase. Any change of the
    /// iterate, or other references, undoes it.
    pub fn prepare_for(&mut self, data: &OcpData) {
        if !self.has_iterate {
            return;
        }
        self.prepare(data);
        self.prepared_for = Some((data.state_ref.clone(), data.input_ref.clone()));
    }

    /// Preparation phase: linearise the dynamics and the cost around the
    /// iterate; in the sparse form also write P, q, A and all of b but the
    /// initial-state rows, which need the measurement.
    pub fn prepare(&mut self, data: &OcpData) {
        let n = self.structure.horizon;
        let dt = self.structure.dt;
        let cost = self.structure.cost;
        for k in 0..n {
            let u = self.us[k];
            self.lin[k] = rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), dt);
            self.defects[k] = self.lin[k].next - self.xs[k + 1];
            self.models[k] = cost.stage(&self.xs[k], &self.us[k], &data.state_ref[k], &data.input_ref[k]);
        }
        self.models[n] = cost.terminal(&self.xs[n], &data.state_ref[n]);
        if self.uses_exact_hessian() {
            for k in 0..n {
                let m = &self.models[k];
                let mut g = Matrix5::zeros();
                g.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.hxx);
                (g[(3, 3)], g[(4, 4)]) = (m.huu[0], m.huu[1]);
                if self.has_multipliers {
                    let curv = dynamics_curvature(&self.xs[k], &self.us[k], dt, &self.lambdas[k + 1]);

                    let mut view = g.fixed_view_mut::<3, 3>(2, 2);
                    view += curv;
                }
                self.blocks[k] = 0.5 * (g + g.transpose());
            }
        }
        if self.settings.qp_form == QpForm::Sparse {
            for k in 0..=n {
                let xi = OcpStructure::x_index(k);
                self.q[xi..xi + 3].copy_from_slice(self.models[k].gx.as_slice());
                if k < n {
                    let ui = OcpStructure::u_index(k);
                    self.q[ui..ui + 2].copy_from_slice(self.models[k].gu.as_slice());
                }
                if k < n {
                    self.b[NX * (k + 1)..NX * (k + 2)].copy_from_slice(self.defects[k].as_slice());
                }
            }
            let zero = vec![Vector3::zeros(); n + 1];
            self.write_inequality_margins(data, &zero);
            self.assemble_values();
        }
    }

    /// Feedback phase: embed the initial state, (condense,) solve the QP and
    /// take the full step. Returns Clarabel's status, its iterations and the
    /// step's ∞-norm. This is the QP of a new measurement, so it always goes
    /// to Clarabel (polished when `polish` is on).
    pub fn feedback(&mut self, data: &OcpData) -> (SolverStatus, u32, Result<f64, SqpStatus>) {
        self.feedback_with(data, false).0
    }

    /// With `hot_start`, the QP is first tried on the previous QP's active
    /// set ([`Self::solve_on_active_set`]) and goes to Clarabel only when
    /// that answer does not verify.
    fn feedback_with(&mut self, data: &OcpData, hot_start: bool) -> ((SolverStatus, u32, Result<f64, SqpStatus>), Answer) {
        let d0 = data.x0 - self.xs[0];
        match self.settings.qp_form {
            QpForm::Sparse => self.b[0..3].copy_from_slice(d0.as_slice()),
            QpForm::Condensed => self.condense(data, d0),
        }
        let condensed = self.settings.qp_form == QpForm::Condensed;
        let finite = |v: &[f64]| v.iter().all(|v| v.is_finite());
        let data_finite = finite(&self.b)
            && if condensed {
                finite(self.hess.as_slice()) && finite(self.grad.as_slice())
            } else {
                finite(&self.q) && finite(&self.a_nz) && finite(&self.p_nz)
            };
        if !data_finite {
            return ((SolverStatus::Unsolved, 0, Err(SqpStatus::NonFinite)), Answer::Clarabel);
        }
        if hot_start && condensed {
            if let Some(du) = self.active.as_deref().and_then(|a| self.solve_on_active_set(a)) {
                self.step_is_exact = true;
                let step = self.take_step(data, d0, du.as_slice());
                return ((SolverStatus::Solved, 0, Ok(step)), Answer::ActiveSet);
            }
        }
        if condensed && self.settings.box_qp_iterations > 0 && self.path_rows.is_empty() && self.term_rows.is_empty() {
            if let Some(du) = self.solve_box_qp() {
                let step = self.take_step(data, d0, du.as_slice());
                return ((SolverStatus::Solved, 0, Ok(step)), Answer::BoxQp);
            }
        }
        if condensed {
            self.choose_qp_model();
            self.assemble_values();
        }
        self.active = None;
        let (mut status, mut iters) = match self.solve_qp() {
            Ok(x) => x,
            Err(()) => return ((SolverStatus::Unsolved, 0, Err(SqpStatus::QpFailed)), Answer::Clarabel),
        };
        let mut how = Answer::Clarabel;
        if self.polishes() && self.settings.qp.is_loose() {
            if Self::usable(status) {
                if let Some(du) = self.polish_solution() {
                    self.step_is_exact = true;
                    let step = self.take_step(data, d0, du.as_slice());
                    return ((status, iters, Ok(step)), Answer::Polished);
                }
            }
            // The loose solve failed or its active set did not verify: solve it tight.
            match self.resolve_with(self.settings.qp.exact()) {
                Ok((s2, i2)) => {
                    (status, iters, how) = (s2, iters + i2, Answer::Retried);
                }
                Err(()) => return ((SolverStatus::Unsolved, iters, Err(SqpStatus::QpFailed)), Answer::Retried),
            }
        }
        if !Self::usable(status) {
            return ((status, iters, Err(SqpStatus::QpFailed)), how);
        }
        let sol = &self.solver.as_ref().expect("solver exists after solve_qp").solution;
        if !sol.x.iter().all(|v| v.is_finite()) {
            return ((status, iters, Err(SqpStatus::NonFinite)), how);
        }
        if self.polishes() {
            if let Some(du) = self.polish_solution() {
                self.step_is_exact = true;
                let step = self.take_step(data, d0, du.as_slice());
                return ((status, iters, Ok(step)), if how == Answer::Retried { how } else { Answer::Polished });
            }
        } else if condensed {
            self.active = self.solution_active_set();
        }
        let x = std::mem::take(&mut self.solver.as_mut().expect("solver exists").solution.x);
        self.step_is_exact = self.qp_is_exact;
        let step = self.take_step(data, d0, &x);
        self.solver.as_mut().expect("solver exists").solution.x = x;
        ((status, iters, Ok(step)), how)
    }

    /// Takes a QP solution's step: the direction (Δu, and Δq by forward
    /// substitution in the condensed form), the multipliers it implies, and
    /// the step itself, whole or shortened by the line search. Returns the
    /// full step's ∞-norm.
    fn take_step(&mut self, data: &OcpData, d0: Vector3<f64>, x: &[f64]) -> f64 {
        let n = self.structure.horizon;
        let step = self.direction(d0, x);
        self.update_multipliers();
        let search = self.settings.mode == SqpMode::Converged && self.settings.globalization == Globalization::MeritBacktracking && step > 1e-6;
        let alpha = if search { self.line_search(data) } else { 1.0 };
        self.last_alpha = alpha;
        for k in 0..=n {
            self.xs[k] += alpha * self.dxs[k];
            if k < n {
                self.us[k] += alpha * self.dus[k];
            }
        }
        step
    }

    /// The QP's step into `dxs`/`dus`; returns its ∞-norm. In the condensed
    /// form `x` holds only Δu and the state steps follow by forward
    /// substitution of the linearised dynamics.
    fn direction(&mut self, d0: Vector3<f64>, x: &[f64]) -> f64 {
        let n = self.structure.horizon;
        let mut step: f64 = 0.0;
        let mut dx = d0;
        for k in 0..=n {
            let du = match self.settings.qp_form {
                QpForm::Sparse => {
                    let xi = OcpStructure::x_index(k);
                    dx = Vector3::new(x[xi], x[xi + 1], x[xi + 2]);
                    (k < n).then(|| {
                        let ui = OcpStructure::u_index(k);
                        Vector2::new(x[ui], x[ui + 1])
                    })
                }
                QpForm::Condensed => (k < n).then(|| Vector2::new(x[NU * k], x[NU * k + 1])),
            };
            self.dxs[k] = dx;
            step = step.max(dx.amax());
            if let Some(du) = du {
                self.dus[k] = du;
                step = step.max(du.amax());
                dx = self.lin[k].a * dx + self.lin[k].b * du + self.defects[k];
            }
        }
        step
    }

    /// The exact Hessian applies: asked for, condensed form, no state boxes.
    fn uses_exact_hessian(&self) -> bool {
        self.settings.hessian == Hessian::Exact && self.settings.qp_form == QpForm::Condensed && self.path_rows.is_empty() && self.term_rows.is_empty()
    }

    /// The OCP cost at the current iterate.
    pub fn cost(&self, data: &OcpData) -> f64 {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        (0..n).map(|k| c.stage(&self.xs[k], &self.us[k], &data.state_ref[k], &data.input_ref[k]).value).sum::<f64>()
            + c.terminal(&self.xs[n], &data.state_ref[n]).value
    }

    /// Largest dynamics defect of the current iterate.
    pub fn max_defect(&self) -> f64 {
        (0..self.structure.horizon)
            .map(|k| {
                let u = self.us[k];
                let f = rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), self.structure.dt).next;
                (f - self.xs[k + 1]).amax()
            })
            .fold(0.0, f64::max)
    }
}
