//! The six trajectory-tracking controllers of the paper behind one interface.
//!
//! A [`Controller`] maps (time, state estimate, reference window) to a
//! [`ControlOutput`]: the `(v, ω)` command plus [`Diagnostics`]. Every
//! controller is pure and synchronous; the agent loop, the simulator and the
//! server all call the same code. Controllers are built by name with
//! [`build`] from a [`ControllerParams`] whose defaults are Table 1.
//!
//! Whatever happens inside, the command that leaves a controller is finite
//! and inside its [`Limits`]: [`Limits::enforce`] is the last thing every
//! controller does.

pub mod check;
pub mod clf;
pub mod limits;
pub mod mpsmc;
pub mod nmpc;
pub mod params;
pub mod pd;
pub mod smc;
pub mod tbnmpc;
pub mod tube;
pub mod variant;

pub use check::ParamError;
pub use limits::Limits;
pub use params::{ControllerKind, ControllerParams, ParamOverrides};

use crate::geometry::{Pose, Twist};
use crate::reference::ReferenceWindow;
use serde::{Deserialize, Serialize};

/// What happened inside a control step. Solver failures are reported here,
/// never hidden.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlStatus {
    /// A closed-form law produced the command.
    Ok,
    /// The NMPC's SQP converged to its tolerance.
    Converged,
    /// Real-time iteration: one QP was solved, by design.
    RealTimeIteration,
    /// The SQP hit its iteration cap; the last iterate is used.
    MaxIterations,
    /// A QP failed or returned non-finite numbers; the shifted previous plan is used.
    FallbackPlan,
    /// Too many consecutive failures; the controller commands a stop.
    SafeStop,
    /// The state or reference was not finite, or the window was too short; stop commanded.
    InvalidInput,
}

impl ControlStatus {
    /// True when the command came from a fresh, successful computation.
    pub fn is_nominal(&self) -> bool {
        matches!(self, Self::Ok | Self::Converged | Self::RealTimeIteration | Self::MaxIterations)
    }
}

/// Per-step diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    pub status: ControlStatus,
    /// SQP iterations (0 for closed-form laws), summed over all stages of a tube controller.
    pub iterations: u32,
    /// Interior-point iterations inside Clarabel, summed.
    pub qp_iterations: u32,
    /// Wall-clock time of the step [µs]. Measured, never fed back into the command.
    pub solve_time_us: f64,
    /// Optimal cost of the (ancillary) OCP, when there is one.
    pub cost: Option<f64>,
    /// The nominal state z_0 of a tube controller (TBNMPC, MPSMC).
    pub nominal: Option<Pose>,
    /// True when a tube controller re-initialised its nominal state from the estimate.
    pub reinitialised: bool,
    /// Consecutive solver failures so far.
    pub consecutive_failures: u32,
    /// Sliding surfaces (s1, s2) for SMC and MPSMC.
    pub surfaces: Option<[f64; 2]>,
    /// The SQP's convergence at the (last) OCP's returned plan: exact-penalty
    /// merit, primal residual (largest defect) and dual residual (input
    /// stationarity). None for closed-form laws.
    #[serde(default)]
    pub convergence: Option<Convergence>,
}

/// How converged an OCP's plan is (`ocp::SqpResult`'s figures).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    pub merit: f64,
    pub primal_residual: f64,
    pub dual_residual: f64,
}

impl Diagnostics {
    pub fn closed_form() -> Self {
        Self {
            status: ControlStatus::Ok,
            iterations: 0,
            qp_iterations: 0,
            solve_time_us: 0.0,
            cost: None,
            nominal: None,
            reinitialised: false,
            consecutive_failures: 0,
            surfaces: None,
            convergence: None,
        }
    }

    pub fn with_status(status: ControlStatus) -> Self {
        Self { status, ..Self::closed_form() }
    }
}

/// A command and how it was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlOutput {
    pub command: Twist,
    pub diagnostics: Diagnostics,
}

impl ControlOutput {
    /// A zero command with the given status (used on invalid input and safe stop).
    pub fn stop(status: ControlStatus) -> Self {
        Self { command: Twist::ZERO, diagnostics: Diagnostics::with_status(status) }
    }
}

/// A trajectory-tracking controller.
/// The motor loop's period [s]: (v, ω) commands at 25 Hz. A controller
/// period must be at least this.
pub const MOTOR_PERIOD_S: f64 = 0.04;

/// Table 1's sampling time T [s], the period of the closed-form laws.
pub const TABLE1_PERIOD_S: f64 = 0.2;

/// When a controller runs and what reference it needs, from its own
/// parameters: the loop derives its tick divisors and reference sampling
/// from this, never from a guess.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Control period [s]: the MPCs' `dt`, Table 1's T for the closed-form laws.
    pub period_s: f64,
    /// Reference samples per step, `period_s` apart: the MPCs' `horizon`
    /// (N intervals need N + 1 samples; the window adds its own end).
    pub window: usize,
}

pub trait Controller: Send {
    /// The controller's registry name (`pd`, `clf`, `smc`, `nmpc`, `tbnmpc`, `mpsmc`).
    fn name(&self) -> &'static str;

    /// Computes the command for time `t` [s] from the state estimate and the
    /// window of reference samples starting at `t`. Must be called once per
    /// control period; the optimal controllers warm-start from the last call.
    fn step(&mut self, t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput;

    /// Prepares the next step, between control ticks, from the reference
    /// window that step will get (acados' RTI preparation phase): an
    /// optimal controller shifts its plan and linearises around it, so that
    /// the next [`Controller::step`] only embeds the new estimate and
    /// solves. The next step must give the same window; anything else only
    /// costs the preparation. Default: nothing to prepare.
    fn prepare(&mut self, _next_reference: &ReferenceWindow) {}

    /// Forgets all memory (warm starts, nominal trajectories, filters).
    fn reset(&mut self);

    /// The command limits the controller respects.
    fn limits(&self) -> Limits;
}

/// Checks what every controller needs from its inputs: finite numbers and a
/// window of at least `min_samples` samples.
pub(crate) fn inputs_valid(state: &Pose, reference: &ReferenceWindow, min_samples: usize) -> bool {
    state.is_finite() && reference.samples.len() >= min_samples && reference.is_finite()
}

/// Builds a controller from its parameters, after validating them.
pub fn build(params: &ControllerParams) -> Result<Box<dyn Controller>, ParamError> {
    params.validate()?;
    Ok(match params {
        ControllerParams::Pd(p) => Box::new(pd::Pd::new(p.clone())),
        ControllerParams::Clf(p) => Box::new(clf::Clf::new(p.clone())),
        ControllerParams::Smc(p) => Box::new(smc::Smc::new(p.clone())),
        ControllerParams::Nmpc(p) => Box::new(nmpc::Nmpc::new(p.clone())),
        ControllerParams::Tbnmpc(p) => Box::new(tbnmpc::Tbnmpc::new(p.clone())),
        ControllerParams::Mpsmc(p) => Box::new(mpsmc::Mpsmc::new(p.clone())),
    })
}

/// Builds the named controller with the paper's Table 1 parameters.
pub fn build_default(name: &str) -> Result<Box<dyn Controller>, ParamError> {
    let kind: ControllerKind = name.parse()?;
    build(&ControllerParams::default_for(kind))
}
