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
use crate::ocp::cost::StageModel;
use crate::ocp::newton::{dynamics_curvature, Matrix5};
use crate::ocp::pattern::Pattern;
use crate::ocp::problem::{OcpData, OcpStructure, StateBox};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT, ZeroConeT};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x2, Vector2, Vector3};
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

/// Clarabel settings. With [`SqpSettings::polish`] on (condensed form),
/// Clarabel only has to find the active set: the polish then makes the step
/// exact to round-off, and [`SqpSettings::polish_tolerance`] decides what is
/// accepted. So a polished QP is first solved loosely (`tol_gap`, `tol_feas`
/// = 1e-4: four or five interior-point iterations instead of six to eight at
/// 1e-7) with equilibration and iterative refinement off. When that solve
/// fails or the polish does not verify its active set, the QP is solved
/// again at `exact_tol` with refinement on, and that answer is polished or
/// taken as it is. A QP whose answer is not polished (sparse form, or polish
/// off) is always solved at `exact_tol`: a less accurate step costs the SQP
/// more iterations than a cheaper QP saves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QpSettings {
    /// Interior-point iteration cap. Default 50.
    pub max_iter: u32,
    /// Absolute and relative duality-gap tolerance of a polished QP's first
    /// solve. Default 1e-4.
    pub tol_gap: f64,
    /// Feasibility tolerance of a polished QP's first solve. Default 1e-4.
    pub tol_feas: f64,
    /// Ruiz equilibration (computed once at setup, reused by updates). Default false.
    pub equilibrate: bool,
    /// Iterative refinement of the KKT solves in a polished QP's first
    /// solve (exact solves always refine). Default false.
    pub iterative_refinement: bool,
    /// Gap and feasibility tolerance of every QP that is not polished, and of
    /// the re-solve of a polished QP whose first solve failed or did not
    /// verify. Iteration cap `max_iter`, at least 50. Default 1e-9.
    pub exact_tol: f64,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self { max_iter: 50, tol_gap: 1e-4, tol_feas: 1e-4, equilibrate: false, iterative_refinement: false, exact_tol: 1e-9 }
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

    /// The settings of an exact solve: `exact_tol` and iterative refinement.
    fn exact(&self) -> Self {
        Self { tol_gap: self.exact_tol, tol_feas: self.exact_tol, iterative_refinement: true, max_iter: self.max_iter.max(50), ..*self }
    }

    /// True when the first solve is looser than an exact one.
    fn is_loose(&self) -> bool {
        self.tol_gap.max(self.tol_feas) > self.exact_tol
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
    /// ∞-norm of the step below which the SQP has converged. Default 1e-6:
    /// Gauss–Newton converges linearly here (about two digits per QP), and a
    /// step of 1e-6 leaves the cost within ~1e-10 of its optimum, since the
    /// cost error is second order in the step. `aros-agent ocp` uses 1e-10.
    pub step_tolerance: f64,
    /// How the QP is posed to Clarabel. Default condensed.
    pub qp_form: QpForm,
    /// Condensed form: polish every Clarabel solution (as OSQP does) by
    /// solving the KKT system of its active set exactly, and keep the
    /// polished step when the KKT conditions verify it (see
    /// `SqpSolver::solve_on_active_set`). The step is then exact to
    /// round-off instead of to Clarabel's tolerance. Default true.
    pub polish: bool,
    /// Absolute tolerance of the KKT check that accepts a polished or
    /// hot-started step: multipliers ≥ −tol, rows ≤ b + tol. Independent of
    /// Clarabel's tolerances, so a loose Clarabel solve never loosens an
    /// accepted step. Default 1e-9.
    pub polish_tolerance: f64,
    /// Converged mode, condensed form: hot-start the SQP's later QPs within
    /// one control step on the active set of the previous QP. The QP of a
    /// new measurement always goes to Clarabel; a later QP whose active set
    /// has not changed is answered by the verified active-set solve, and
    /// goes to Clarabel when the verification fails (the active set moved).
    /// Default true. (Accepts the older name `active_set_termination`.)
    #[serde(alias = "active_set_termination")]
    pub active_set_hot_start: bool,
    /// Condensed form: also try the QP of a new measurement on the previous
    /// control step's active set, shifted one interval (input bounds and
    /// state-box rows alike), before Clarabel. In steady tracking the
    /// active set rarely changes, so most steps then need no Clarabel solve
    /// at all (qpOASES-style hot start). Default true.
    ///
    /// **The fallback chain** of every QP, first answer kept:
    /// 1. the hot start: the KKT system of the guessed active set, solved
    ///    exactly and kept only if its KKT conditions verify (multipliers
    ///    ≥ −`polish_tolerance`, every row satisfied to it), which makes it
    ///    the convex QP's optimum whatever guessed the set;
    /// 2. Clarabel, loose (`qp.tol_gap`), then the polish of its active set,
    ///    verified the same way;
    /// 3. Clarabel again at `qp.exact_tol`, polished when that verifies;
    /// 4. Clarabel's own answer at `qp.exact_tol`;
    /// 5. none: the status is `QpFailed` and the controller keeps its
    ///    shifted previous plan.
    pub hot_start_first_qp: bool,
    /// The QP's Hessian. Default Gauss–Newton (the controllers' warm-started
    /// steps); `aros-agent ocp` solves cold problems with the exact one.
    pub hessian: Hessian,
    /// Added to the exact Hessian's diagonal, so its QP is strictly convex. Default 1e-6.
    pub hessian_floor: f64,
    /// How steps are taken. Default merit backtracking.
    pub globalization: Globalization,
    pub qp: QpSettings,
}

/// The second-order model of each QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hessian {
    /// The cost's Gauss–Newton Hessian only (exact for the tracking cost,
    /// whose residuals are linear): cheap, and enough near the reference,
    /// where the multipliers are small. Linear convergence far from it.
    GaussNewton,
    /// Gauss–Newton plus the dynamics' curvature weighted by the last QP's
    /// multipliers (`ocp::newton`), where the condensed Hessian is positive
    /// definite, at least on the free inputs (`SqpSolver::choose_qp_model`):
    /// Newton's quadratic convergence on problems far from their reference.
    /// Condensed form only; problems with state boxes use Gauss–Newton.
    Exact,
}

/// How the QP's step is taken (converged mode; RTI always takes it whole).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Globalization {
    /// The full step.
    FullStep,
    /// Backtracking on the exact-penalty merit `f + μ‖c‖₁` (c: the initial
    /// state and dynamics defects; μ above the largest multiplier), Armijo
    /// condition with η = 1e-4, halving up to 12 times; as acados'
    /// `MERIT_BACKTRACKING`. A step below 1e-6 is taken whole, so the
    /// final iterations keep Newton's rate (no Maratos effect).
    MeritBacktracking,
}

/// A cold initial guess (no previous solution to shift).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColdStart {
    /// The reference inputs, clipped to their bounds, simulated from x0.
    ReferenceRollout,
    /// The reference states (x0 first) and inputs; multiple shooting
    /// closes the defects.
    ReferenceStates,
    /// Zero inputs: standing at x0.
    Standstill,
    /// The first half of the horizon turning at full rate (+1: left, −1:
    /// right) at 0.3 × the speed limit, then the reference inputs; simulated.
    Turn(i8),
}

impl ColdStart {
    /// The multi-start set of a cold solve, the reference rollout first.
    pub const ALL: [ColdStart; 5] = [Self::ReferenceRollout, Self::ReferenceStates, Self::Standstill, Self::Turn(1), Self::Turn(-1)];
}

/// How each SQP subproblem is posed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpForm {
    /// The multiple-shooting QP as it is: variables `[Δq_0, Δu_0, …, Δq_N]`,
    /// dynamics as equality rows. 5N+3 variables, 3(N+1) equalities.
    Sparse,
    /// The same QP with the state deviations eliminated through the
    /// linearised dynamics (full condensing, as acados' `cond_N = N`): 2N
    /// variables, a dense Hessian, inequalities only. The NLP is still
    /// multiple shooting: defects enter the condensed QP and the state
    /// steps are recovered by forward substitution.
    Condensed,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            mode: SqpMode::Converged,
            max_iterations: 20,
            step_tolerance: 1e-6,
            qp_form: QpForm::Condensed,
            polish: true,
            polish_tolerance: 1e-9,
            active_set_hot_start: true,
            hot_start_first_qp: true,
            hessian: Hessian::GaussNewton,
            hessian_floor: 1e-6,
            globalization: Globalization::MeritBacktracking,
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
        matches!(self, Self::Converged | Self::RealTimeIteration | Self::MaxIterations)
    }
}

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
    /// QPs answered by the active-set hot start instead of Clarabel.
    pub active_set_qps: u32,
    /// Clarabel solutions replaced by their verified polished step.
    pub polished_qps: u32,
    /// Polished QPs solved a second time at `qp.exact_tol` because the loose
    /// solve failed or the polish did not verify its active set.
    pub retried_qps: u32,
    /// The exact-penalty merit `f + μ‖c‖₁` at the returned iterate.
    pub merit: f64,
    /// Primal residual: the largest initial-state or dynamics defect (∞-norm).
    pub primal_residual: f64,
    /// Dual residual: the ∞-norm of the Lagrangian's input gradient at the
    /// returned iterate, with first-order multipliers (state-box multipliers
    /// left out), projected on the input bounds.
    pub dual_residual: f64,
    /// Steps shortened by the line search.
    pub backtracked_steps: u32,
}

/// The SQP solver: fixed pattern, persistent Clarabel solver, and iterate.
pub struct SqpSolver {
    structure: OcpStructure,
    settings: SqpSettings,
    p_pattern: Pattern,
    a_pattern: Pattern,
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
            QpForm::Sparse => (3 * (n + 1), structure.n_vars()),
            QpForm::Condensed => (0, 2 * n),
        };
        let m_ineq = 4 * n + n * path_rows.len() + term_rows.len();
        let dummy = StepJacobians { next: Vector3::zeros(), a: Matrix3::zeros(), b: Matrix3x2::zeros() };
        let mut s = Self {
            p_pattern: Pattern::new(0, 0, &[]),
            a_pattern: Pattern::new(0, 0, &[]),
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
            sens: DMatrix::zeros(3 * (n + 1), 2 * n),
            offsets: vec![Vector3::zeros(); n + 1],
            hess: DMatrix::zeros(2 * n, 2 * n),
            hess_qp: DMatrix::zeros(2 * n, 2 * n),
            grad_qp: DVector::zeros(2 * n),
            qp_is_exact: false,
            step_is_exact: false,
            grad: DVector::zeros(2 * n),
            vals: Vec::new(),
            p_nz: Vec::new(),
            a_nz: Vec::new(),
            q: vec![0.0; n_qp],
            b: vec![0.0; m_eq + m_ineq],
            structure,
            settings,
        };
        let mut entries = Vec::new();
        s.emit_p(&mut |r, c, _| entries.push((r, c)));
        s.p_pattern = Pattern::new(n_qp, n_qp, &entries);
        entries.clear();
        s.emit_a(&mut |r, c, _| entries.push((r, c)));
        s.a_pattern = Pattern::new(m_eq + m_ineq, n_qp, &entries);
        s
    }

    pub fn structure(&self) -> &OcpStructure {
        &self.structure
    }

    pub fn settings(&self) -> &SqpSettings {
        &self.settings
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
    }

    /// Shifts the iterate one interval forward for the next control step.
    pub fn shift(&mut self) {
        if !self.has_iterate {
            return;
        }
        let n = self.structure.horizon;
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
            let (bounds, p) = (4 * n, self.path_rows.len());
            let mut shifted = Vec::with_capacity(old.len() + 4 + p);
            for &r in &old {
                if r < bounds {
                    // Input bounds of stage r/4.
                    if r >= 4 {
                        shifted.push(r - 4);
                    }
                    if r / 4 == n - 1 {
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

    /// Overwrites the iterate (e.g. to restore a fallback plan).
    pub fn set_iterate(&mut self, xs: &[Vector3<f64>], us: &[Vector2<f64>]) {
        self.xs.copy_from_slice(xs);
        self.us.copy_from_slice(us);
        self.has_iterate = true;
        self.has_multipliers = false;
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
            active_set_qps: 0,
            polished_qps: 0,
            retried_qps: 0,
            merit: f64::NAN,
            primal_residual: f64::NAN,
            dual_residual: f64::NAN,
            backtracked_steps: 0,
        };
        self.penalty = 0.0;
        let hot = self.settings.mode == SqpMode::Converged && self.settings.active_set_hot_start;
        let hot_first = self.settings.hot_start_first_qp;
        for it in 0..max_it {
            self.prepare(data);
            let ((qp_status, qp_iters, step), how) = self.feedback_with(data, (hot && it > 0) || (hot_first && it == 0));
            result.backtracked_steps += u32::from(self.last_alpha < 1.0);

            result.active_set_qps += u32::from(how == Answer::ActiveSet);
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
        result.cost = self.cost(data);
        result.max_defect = self.max_defect();
        let (primal, dual) = self.residuals(data);
        result.primal_residual = primal;
        result.dual_residual = dual;
        result.merit = result.cost + 2.0 * self.penalty * self.infeasibility(data);
        result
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
                    self.b[3 + 3 * k..6 + 3 * k].copy_from_slice(self.defects[k].as_slice());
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
        if !(self.b.iter().all(|v| v.is_finite())
            && self.q.iter().all(|v| v.is_finite())
            && self.a_nz.iter().all(|v| v.is_finite())
            && self.p_nz.iter().all(|v| v.is_finite()))
        {
            return ((SolverStatus::Unsolved, 0, Err(SqpStatus::NonFinite)), Answer::Clarabel);
        }
        let condensed = self.settings.qp_form == QpForm::Condensed;
        if hot_start && condensed {
            if let Some(du) = self.active.as_deref().and_then(|a| self.solve_on_active_set(a)) {
                self.step_is_exact = true;
                let step = self.take_step(data, d0, du.as_slice());
                return ((SolverStatus::Solved, 0, Ok(step)), Answer::ActiveSet);
            }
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

    fn usable(status: SolverStatus) -> bool {
        matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved)
    }

    /// The active set of Clarabel's last solution (rows with z > s), kept for
    /// the hot start, and the verified step on it, if it verifies.
    fn polish_solution(&mut self) -> Option<DVector<f64>> {
        let active = self.solution_active_set()?;
        let du = self.solve_on_active_set(&active);
        self.active = Some(active);
        du
    }

    /// Rows of Clarabel's last solution whose multiplier exceeds their slack.
    fn solution_active_set(&self) -> Option<Vec<usize>> {
        let sol = &self.solver.as_ref()?.solution;
        if sol.z.len() != self.m_ineq || !sol.x.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some((0..self.m_ineq).filter(|&i| sol.z[i] > sol.s[i]).collect())
    }

    /// Polished answers: condensed form with polish on.
    fn polishes(&self) -> bool {
        self.settings.polish && self.settings.qp_form == QpForm::Condensed
    }

    /// Clarabel's regular settings: loose when the answer is polished, exact
    /// otherwise ([`QpSettings`]).
    fn clarabel_settings(&self) -> DefaultSettings<f64> {
        if self.polishes() {
            self.settings.qp.clarabel()
        } else {
            self.settings.qp.exact().clarabel()
        }
    }

    /// Solves the QP already loaded into Clarabel again with `qp`'s
    /// tolerances, then restores the regular settings.
    fn resolve_with(&mut self, qp: QpSettings) -> Result<(SolverStatus, u32), ()> {
        let regular = self.clarabel_settings();
        let solver = self.solver.as_mut().ok_or(())?;
        solver.update_settings(qp.clarabel()).map_err(|_| ())?;
        solver.solve();
        let out = (solver.solution.status, solver.solution.iterations);
        solver.update_settings(regular).map_err(|_| ())?;
        Ok(out)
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
                QpForm::Condensed => (k < n).then(|| Vector2::new(x[2 * k], x[2 * k + 1])),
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

    /// The dynamics' multipliers the QP step implies, from stationarity in
    /// the states, backwards: λ_N = ∇ℓ_N, λ_k = ∇_q ℓ_k + A_kᵀ λ_{k+1}, each
    /// gradient of the QP's model at the step (state-box multipliers left
    /// out; with boxes the exact Hessian is not used).
    fn update_multipliers(&mut self) {
        let n = self.structure.horizon;
        let exact = self.uses_exact_hessian() && self.step_is_exact;
        self.lambdas[n] = self.models[n].hxx * self.dxs[n] + self.models[n].gx;
        for k in (0..n).rev() {
            let m = &self.models[k];
            let gq = if exact {
                let z = nalgebra::Vector5::new(self.dxs[k][0], self.dxs[k][1], self.dxs[k][2], self.dus[k][0], self.dus[k][1]);
                let pz = self.blocks[k] * z;
                Vector3::new(pz[0], pz[1], pz[2]) + m.gx
            } else {
                m.hxx * self.dxs[k] + m.gx
            };
            self.lambdas[k] = gq + self.lin[k].a.transpose() * self.lambdas[k + 1];
        }
        self.has_multipliers = self.lambdas.iter().all(|l| l.iter().all(|v| v.is_finite()));
    }

    /// The exact Hessian applies: asked for, condensed form, no state boxes.
    fn uses_exact_hessian(&self) -> bool {
        self.settings.hessian == Hessian::Exact && self.settings.qp_form == QpForm::Condensed && self.path_rows.is_empty() && self.term_rows.is_empty()
    }

    /// Halved cost and ‖c‖₁ (initial-state and dynamics defects) at the
    /// iterate moved by `alpha` times the QP step.
    fn trial(&self, data: &OcpData, alpha: f64) -> (f64, f64) {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        let x = |k: usize| self.xs[k] + alpha * self.dxs[k];
        let mut infeasible = (data.x0 - x(0)).abs().sum();
        let mut f = 0.0;
        for k in 0..n {
            let (xk, uk) = (x(k), self.us[k] + alpha * self.dus[k]);
            f += c.stage(&xk, &uk, &data.state_ref[k], &data.input_ref[k]).value;
            let next = crate::model::rk4_step(&crate::geometry::Pose::new(xk[0], xk[1], xk[2]), &Twist::new(uk[0], uk[1]), self.structure.dt);
            infeasible += (Vector3::new(next.x, next.y, next.theta) - x(k + 1)).abs().sum();
        }
        f += c.terminal(&x(n), &data.state_ref[n]).value;
        (0.5 * f, infeasible)
    }

    /// ‖c‖₁ at the iterate.
    fn infeasibility(&self, data: &OcpData) -> f64 {
        self.trial(data, 0.0).1
    }

    /// Backtracking on the merit φ = f/2 + μ‖c‖₁ along the QP step; the
    /// penalty μ is raised to 1.1 × the largest multiplier. Returns the step
    /// factor: the first of 1, ½, ¼, … (12 halvings) with φ below the Armijo
    /// line, or the last tried.
    fn line_search(&mut self, data: &OcpData) -> f64 {
        let n = self.structure.horizon;
        let lambda_max = self.lambdas.iter().map(|l| l.amax()).fold(0.0, f64::max);
        self.penalty = self.penalty.max(1.1 * lambda_max + 1e-9);
        let (f0, c0) = self.trial(data, 0.0);
        let phi0 = f0 + self.penalty * c0;
        let slope: f64 = (0..n).map(|k| self.models[k].gx.dot(&self.dxs[k]) + self.models[k].gu.dot(&self.dus[k])).sum::<f64>()
            + self.models[n].gx.dot(&self.dxs[n])
            - self.penalty * c0;
        if !(slope < 0.0 && phi0.is_finite()) {
            return 1.0;
        }
        let mut alpha = 1.0;
        for _ in 0..12 {
            let (f, c) = self.trial(data, alpha);
            if f + self.penalty * c <= phi0 + 1e-4 * alpha * slope {
                return alpha;
            }
            alpha *= 0.5;
        }
        alpha
    }

    /// Primal and dual residuals at the iterate (full cost units): the
    /// largest defect, and the Lagrangian's input gradient with first-order
    /// multipliers (λ_N = ∇ℓ_N, λ_k = ∇_q ℓ_k + A_kᵀ λ_{k+1}), projected on
    /// the input bounds (at a bound only the wrong sign counts).
    fn residuals(&self, data: &OcpData) -> (f64, f64) {
        let n = self.structure.horizon;
        let c = self.structure.cost;
        let mut primal = (data.x0 - self.xs[0]).amax();
        let mut lambda = c.terminal(&self.xs[n], &data.state_ref[n]).gx;
        let mut dual: f64 = 0.0;
        for k in (0..n).rev() {
            let u = self.us[k];
            let j = rk4_step_with_jacobians(&self.xs[k], &Twist::new(u[0], u[1]), self.structure.dt);
            primal = primal.max((j.next - self.xs[k + 1]).amax());
            let m = c.stage(&self.xs[k], &u, &data.state_ref[k], &data.input_ref[k]);
            let r = m.gu + j.b.transpose() * lambda;
            let (lo, hi) = data.input_bounds[k];
            for i in 0..2 {
                let v = if u[i] >= hi[i] - 1e-9 {
                    r[i].max(0.0)
                } else if u[i] <= lo[i] + 1e-9 {
                    (-r[i]).max(0.0)
                } else {
                    r[i].abs()
                };
                dual = dual.max(v);
            }
            lambda = m.gx + j.a.transpose() * lambda;
        }
        (primal, 2.0 * dual)
    }

    /// The condensed QP solved as the equality-constrained QP of the
    /// inequality rows `active`: `[H Aₐᵀ; Aₐ 0][Δu; z] = [−g; bₐ]`, solved
    /// densely. Returns Δu only when it is the QP's exact solution: z ≥ 0 and
    /// every other row satisfied. These KKT conditions are sufficient, the QP
    /// being convex, so a returned step is the QP's optimum whatever produced
    /// the active set; anything else returns None.
    fn solve_on_active_set(&self, active: &[usize]) -> Option<DVector<f64>> {
        if self.path_rows.is_empty() && self.term_rows.is_empty() {
            return self.solve_on_active_bounds(active);
        }
        let nv = self.n_qp;
        let mut a = DMatrix::<f64>::zeros(self.m_ineq, nv);
        self.emit_a(&mut |r, c, v| a[(r, c)] = v);
        let na = active.len();
        let mut kkt = DMatrix::<f64>::zeros(nv + na, nv + na);
        kkt.view_mut((0, 0), (nv, nv)).copy_from(&self.hess);
        let mut rhs = DVector::<f64>::zeros(nv + na);
        rhs.rows_mut(0, nv).copy_from(&(-&self.grad));
        for (j, &i) in active.iter().enumerate() {
            for c in 0..nv {
                kkt[(nv + j, c)] = a[(i, c)];
                kkt[(c, nv + j)] = a[(i, c)];
            }
            rhs[nv + j] = self.b[i];
        }
        let sol_kkt = kkt.lu().solve(&rhs)?;
        let du = sol_kkt.rows(0, nv).into_owned();
        let tol = self.settings.polish_tolerance;
        let duals_ok = sol_kkt.rows(nv, na).iter().all(|&z| z >= -tol);
        let ax = &a * &du;
        let primal_ok = (0..self.m_ineq).all(|i| ax[i] <= self.b[i] + tol);
        (duals_ok && primal_ok && du.iter().all(|v| v.is_finite())).then_some(du)
    }

    /// [`Self::solve_on_active_set`] when every inequality is an input bound
    /// (no state boxes): row 2j is Δu_j ≤ b_2j, row 2j+1 is −Δu_j ≤ b_2j+1.
    /// Active bounds fix their variables; the free ones solve
    /// H_FF Δu_F = −(g_F + H_FA Δu_A) by Cholesky; the multiplier of an
    /// active bound is ∓(HΔu + g)_j and must be ≥ 0. Same answer as the
    /// general KKT solve, a fraction of its cost.
    fn solve_on_active_bounds(&self, active: &[usize]) -> Option<DVector<f64>> {
        let nv = self.n_qp;
        let mut fixed: Vec<Option<f64>> = vec![None; nv];
        for &row in active {
            let j = row / 2;
            let v = if row % 2 == 0 { self.b[row] } else { -self.b[row] };
            if fixed[j].replace(v).is_some() {
                return None; // both bounds of one input: degenerate, leave it to Clarabel
            }
        }
        let free: Vec<usize> = (0..nv).filter(|&j| fixed[j].is_none()).collect();
        let mut du = DVector::<f64>::from_iterator(nv, fixed.iter().map(|f| f.unwrap_or(0.0)));
        if !free.is_empty() {
            let hff = DMatrix::<f64>::from_fn(free.len(), free.len(), |r, c| self.hess[(free[r], free[c])]);
            let rhs = DVector::<f64>::from_fn(free.len(), |r, _| {
                let j = free[r];
                -(self.grad[j] + (0..nv).filter(|&i| fixed[i].is_some()).map(|i| self.hess[(j, i)] * du[i]).sum::<f64>())
            });
            let x = hff.cholesky()?.solve(&rhs);
            for (r, &j) in free.iter().enumerate() {
                du[j] = x[r];
            }
        }
        let tol = self.settings.polish_tolerance;
        let residual = &self.hess * &du + &self.grad;
        for j in 0..nv {
            let ok = match fixed[j] {
                // Upper bound active: z = −r ≥ 0; lower: z = r ≥ 0.
                Some(_) if active.contains(&(2 * j)) => residual[j] <= tol,
                Some(_) => residual[j] >= -tol,
                None => du[j] <= self.b[2 * j] + tol && -du[j] <= self.b[2 * j + 1] + tol,
            };
            if !ok || !du[j].is_finite() {
                return None;
            }
        }
        Some(du)
    }

    /// Creates the Clarabel solver on first use, otherwise updates its data,
    /// then solves.
    fn solve_qp(&mut self) -> Result<(SolverStatus, u32), ()> {
        let solver = match self.solver.as_mut() {
            Some(s) => {
                s.update_P(&self.p_nz).map_err(|_| ())?;
                s.update_A(&self.a_nz).map_err(|_| ())?;
                s.update_q(&self.q).map_err(|_| ())?;
                s.update_b(&self.b).map_err(|_| ())?;
                s
            }
            None => {
                let p: CscMatrix<f64> = self.p_pattern.matrix(self.p_nz.clone());
                let a: CscMatrix<f64> = self.a_pattern.matrix(self.a_nz.clone());
                let mut cones: Vec<SupportedConeT<f64>> = Vec::with_capacity(2);
                if self.m_eq > 0 {
                    cones.push(ZeroConeT(self.m_eq));
                }
                cones.push(NonnegativeConeT(self.m_ineq));
                let s = DefaultSolver::new(&p, &self.q, &a, &self.b, &cones, self.clarabel_settings()).map_err(|_| ())?;
                self.solver.insert(s)
            }
        };
        solver.solve();
        Ok((solver.solution.status, solver.solution.iterations))
    }

    /// Full condensing: Δq_k = S_k Δu + c_k with S_0 = 0, c_0 = d_0,
    /// S_{k+1} = A_k S_k + B_k E_k, c_{k+1} = A_k c_k + d_k; then
    /// H = Σ S_kᵀ H_k S_k + diag(R), g = Σ S_kᵀ (H_k c_k + g_k) + g_u.
    fn condense(&mut self, data: &OcpData, d0: Vector3<f64>) {
        let n = self.structure.horizon;
        self.sens.fill(0.0);
        self.offsets[0] = d0;
        for k in 0..n {
            let l = self.lin[k];
            for c in 0..2 * k {
                let col = Vector3::new(self.sens[(3 * k, c)], self.sens[(3 * k + 1, c)], self.sens[(3 * k + 2, c)]);
                let nc = l.a * col;
                for r in 0..3 {
                    self.sens[(3 * k + 3 + r, c)] = nc[r];
                }
            }
            for c in 0..2 {
                for r in 0..3 {
                    self.sens[(3 * k + 3 + r, 2 * k + c)] = l.b[(r, c)];
                }
            }
            self.offsets[k + 1] = l.a * self.offsets[k] + self.defects[k];
        }
        self.hess.fill(0.0);
        self.grad.fill(0.0);
        let exact = self.uses_exact_hessian();
        if exact {
            self.hess_qp.fill(0.0);
            self.grad_qp.fill(0.0);
        }
        for k in 0..n {
            let m = &self.models[k];
            if exact {
                // Stage k's block over (Δq_k, Δu_k) = M_k Δu + (c_k, 0), M_k = [S_k; E_k].
                let cols = 2 * k + 2;
                let mut mk = DMatrix::<f64>::zeros(5, cols);
                mk.view_mut((0, 0), (3, cols)).copy_from(&self.sens.view((3 * k, 0), (3, cols)));
                (mk[(3, 2 * k)], mk[(4, 2 * k + 1)]) = (1.0, 1.0);
                let p = self.blocks[k];
                let pm = p * &mk;
                let mut hv = self.hess.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &mk, &pm, 1.0);
                let c = self.offsets[k];
                let c5 = nalgebra::Vector5::new(c[0], c[1], c[2], 0.0, 0.0);
                let g5 = nalgebra::Vector5::new(m.gx[0], m.gx[1], m.gx[2], m.gu[0], m.gu[1]);
                let mut gv = self.grad.rows_mut(0, cols);
                gv.gemv_tr(1.0, &mk, &(p * c5 + g5), 1.0);
                // The Gauss–Newton model alongside, for when the exact one is not convex.
                let mut gn = Matrix5::zeros();
                gn.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.hxx);
                (gn[(3, 3)], gn[(4, 4)]) = (m.huu[0], m.huu[1]);
                let gm = gn * &mk;
                let mut hv = self.hess_qp.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &mk, &gm, 1.0);
                let mut gv = self.grad_qp.rows_mut(0, cols);
                gv.gemv_tr(1.0, &mk, &(gn * c5 + g5), 1.0);
            } else {
                for i in 0..2 {
                    self.hess[(2 * k + i, 2 * k + i)] += m.huu[i];
                    self.grad[2 * k + i] += m.gu[i];
                }
            }
        }
        for k in (if exact { n } else { 1 })..=n {
            let m = &self.models[k];
            let cols = 2 * k;
            let sk = self.sens.view((3 * k, 0), (3, cols));
            let hs = m.hxx * sk;
            let mut hv = self.hess.view_mut((0, 0), (cols, cols));
            hv.gemm_tr(1.0, &sk, &hs, 1.0);
            let gk = m.hxx * self.offsets[k] + m.gx;
            let mut gv = self.grad.rows_mut(0, cols);
            gv.gemv_tr(1.0, &sk, &gk, 1.0);
            if exact {
                let mut hv = self.hess_qp.view_mut((0, 0), (cols, cols));
                hv.gemm_tr(1.0, &sk, &hs, 1.0);
                let mut gv = self.grad_qp.rows_mut(0, cols);
                gv.gemv_tr(1.0, &sk, &gk, 1.0);
            }
        }
        if exact {
            self.choose_qp_model();
            self.q.copy_from_slice(self.grad_qp.as_slice());
        } else {
            self.q.copy_from_slice(self.grad.as_slice());
        }
        let offsets = std::mem::take(&mut self.offsets);
        self.write_inequality_margins(data, &offsets);
        self.offsets = offsets;
        self.assemble_values();
    }

    /// Which model Clarabel solves. The exact condensed (reduced) Hessian
    /// when it is positive definite (a Cholesky factorisation decides), so
    /// the step is Newton's. Otherwise the Gauss–Newton QP, already in
    /// `hess_qp`/`grad_qp`, finds the active set: the polish then tries the
    /// exact model on that active set (it needs the exact Hessian positive
    /// definite only on the free inputs, and verifies the KKT conditions),
    /// and the Gauss–Newton step stands when it does not verify, as it
    /// does in a saddle region far from any minimum. `hessian_floor` is
    /// added to both diagonals.
    fn choose_qp_model(&mut self) {
        let dim = self.hess.nrows();
        for i in 0..dim {
            self.hess[(i, i)] += self.settings.hessian_floor;
            self.hess_qp[(i, i)] += self.settings.hessian_floor;
        }
        self.qp_is_exact = self.hess.clone().cholesky().is_some();
        if self.qp_is_exact {
            self.hess_qp.copy_from(&self.hess);
            self.grad_qp.copy_from(&self.grad);
        }
    }

    /// Writes the inequality part of b. `offsets[k]` is the part of Δq_k
    /// that does not depend on the QP variables (zero in the sparse form).
    fn write_inequality_margins(&mut self, data: &OcpData, offsets: &[Vector3<f64>]) {
        let n = self.structure.horizon;
        let mut r = self.m_eq;
        for k in 0..n {
            let (lo, hi) = data.input_bounds[k];
            for i in 0..2 {
                self.b[r] = hi[i] - self.us[k][i];
                self.b[r + 1] = self.us[k][i] - lo[i];
                r += 2;
            }
        }
        if !self.path_rows.is_empty() {
            for (k, bound) in data.state_bounds.iter().enumerate().map(|(i, b)| (i + 1, b)) {
                let (lo, hi) = bound.vectors();
                let x = self.xs[k] + offsets[k];
                for &(i, upper) in &self.path_rows {
                    self.b[r] = margin(upper, x[i], lo[i], hi[i]);
                    r += 1;
                }
            }
        }
        if let Some(tb) = data.terminal_bound.filter(|_| !self.term_rows.is_empty()) {
            let (lo, hi) = tb.vectors();
            let x = self.xs[n] + offsets[n];
            for &(i, upper) in &self.term_rows {
                self.b[r] = margin(upper, x[i], lo[i], hi[i]);
                r += 1;
            }
        }
        debug_assert_eq!(r, self.m_eq + self.m_ineq);
    }

    /// Emits P and A values in pattern order and scatters them into CSC order.
    fn assemble_values(&mut self) {
        let mut vals = std::mem::take(&mut self.vals);
        vals.clear();
        self.emit_p(&mut |_, _, v| vals.push(v));
        self.p_pattern.scatter(&vals, &mut self.p_nz);
        vals.clear();
        self.emit_a(&mut |_, _, v| vals.push(v));
        self.a_pattern.scatter(&vals, &mut self.a_nz);
        self.vals = vals;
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

    /// Emits P's upper-triangular entries in a fixed order, with the current
    /// values (placeholders while the pattern is built).
    fn emit_p(&self, emit: &mut impl FnMut(usize, usize, f64)) {
        let n = self.structure.horizon;
        if self.settings.qp_form == QpForm::Condensed {
            for c in 0..2 * n {
                for r in 0..=c {
                    emit(r, c, if self.uses_exact_hessian() { self.hess_qp[(r, c)] } else { self.hess[(r, c)] });
                }
            }
            return;
        }
        let dense = self.structure.cost.dense_state_hessian();
        for k in 0..=n {
            let m = &self.models[k];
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

    /// Emits A's entries in a fixed order. Sparse rows: initial state,
    /// dynamics, input box, path box, terminal box. Condensed rows: input
    /// box, path box and terminal box, the state rows dense in Δu through S.
    fn emit_a(&self, emit: &mut impl FnMut(usize, usize, f64)) {
        let n = self.structure.horizon;
        let sparse = self.settings.qp_form == QpForm::Sparse;
        let u_col = |k: usize| {
            if sparse {
                OcpStructure::u_index(k)
            } else {
                2 * k
            }
        };
        if sparse {
            for i in 0..3 {
                emit(i, i, 1.0);
            }
            for k in 0..n {
                let row = 3 + 3 * k;
                let (xi, ui, xn) = (OcpStructure::x_index(k), OcpStructure::u_index(k), OcpStructure::x_index(k + 1));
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
        }
        let mut r = self.m_eq;
        for k in 0..n {
            for i in 0..2 {
                emit(r, u_col(k) + i, 1.0);
                emit(r + 1, u_col(k) + i, -1.0);
                r += 2;
            }
        }
        let mut state_row = |r: &mut usize, k: usize, i: usize, upper: bool| {
            let sgn = if upper { 1.0 } else { -1.0 };
            if sparse {
                emit(*r, OcpStructure::x_index(k) + i, sgn);
            } else {
                for c in 0..2 * k {
                    emit(*r, c, sgn * self.sens[(3 * k + i, c)]);
                }
            }
            *r += 1;
        };
        for k in 1..=n {
            for &(i, upper) in &self.path_rows {
                state_row(&mut r, k, i, upper);
            }
        }
        for &(i, upper) in &self.term_rows {
            state_row(&mut r, n, i, upper);
        }
    }
}
