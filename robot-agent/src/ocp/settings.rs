//! The SQP's settings, with their documented defaults, and what a solve
//! reports: the problem-independent half of `ocp::sqp`, as Clarabel.rs keeps
//! `DefaultSettings` apart from its solver.

use clarabel::solver::{DefaultSettings, SolverStatus};
use serde::{Deserialize, Serialize};

/// How many QPs a call solves.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    pub(crate) fn clarabel(&self) -> DefaultSettings<f64> {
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
    pub(crate) fn exact(&self) -> Self {
        Self { tol_gap: self.exact_tol, tol_feas: self.exact_tol, iterative_refinement: true, max_iter: self.max_iter.max(50), ..*self }
    }

    /// True when the first solve is looser than an exact one.
    pub(crate) fn is_loose(&self) -> bool {
        self.tol_gap.max(self.tol_feas) > self.exact_tol
    }
}

/// SQP settings.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// 2. with input bounds as the only inequalities (no state boxes), the
    ///    primal–dual active-set box-QP solver (`ocp::box_qp`, see
    ///    [`SqpSettings::box_qp_iterations`]) from the same guess, its answer
    ///    verified the same way;
    /// 3. Clarabel, loose (`qp.tol_gap`), then the polish of its active set,
    ///    verified the same way;
    /// 4. Clarabel again at `qp.exact_tol`, polished when that verifies;
    /// 5. Clarabel's own answer at `qp.exact_tol`;
    /// 6. none: the status is `QpFailed` and the controller keeps its
    ///    shifted previous plan.
    pub hot_start_first_qp: bool,
    /// Factorisations the box-QP solver may take before Clarabel takes over
    /// (step 2 of the fallback chain above); 0 turns the solver off, so
    /// every QP the hot start cannot answer goes to Clarabel. Condensed
    /// form, input bounds only. Default 12: in closed loop and on the hard
    /// cold fixture it converges in 1–4, and a QP it cycles on is better
    /// left to the interior point early.
    pub box_qp_iterations: u32,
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
            box_qp_iterations: 12,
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
    /// QPs answered by the box-QP solver instead of Clarabel.
    pub box_qps: u32,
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
