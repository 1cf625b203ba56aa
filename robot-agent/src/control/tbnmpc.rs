//! Tube-based NMPC, Section 4.6 (Mayne et al. 2011).
//!
//! Two OCPs per step:
//! 1. the **nominal** NMPC ([`NominalPlanner`]) on the undisturbed model with
//!    the tightened sets Z = αX and V = βU (Eq. 36), starting from its own
//!    previous prediction;
//! 2. the **ancillary** NMPC (Eqs. 37–38) from the estimate q̂, which tracks
//!    the nominal states z*_k and inputs v*_k under the full constraints X, U.
//!
//! The ancillary terminal condition: the paper imposes a terminal set; we
//! use the terminal cost ‖q_N − z*_N‖²_P (P = Q) plus the optional terminal
//! box, rather than Mayne's equality q_N = z*_N, which is infeasible whenever
//! a disturbance pushes the robot further than the input box can recover in
//! N steps, exactly the situation the tube is for.

use crate::control::check::{self, ParamError};
use crate::control::nmpc::{diagnostics_from, validate_box, validate_common, MpcCore, Weights};
use crate::control::tube::{NominalPlanner, ReinitPolicy};
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Limits};
use crate::geometry::{Pose, Twist};
use crate::ocp::{OcpData, OcpStructure, SqpSettings, StateBox};
use crate::reference::ReferenceWindow;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// TBNMPC parameters, Table 1.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TbnmpcParams {
    pub horizon: usize,
    pub dt: f64,
    /// Q_nom = diag[1, 1, 1.3], R_nom = diag[1, 1].
    pub nominal: Weights,
    /// Q_aux = diag[1, 1, 1.3], R_aux = diag[1, 1].
    pub ancillary: Weights,
    /// State tightening Z = αX, α ∈ (0, 1]. Default 0.9.
    pub alpha: f64,
    /// Input tightening V = βU, β ∈ (0, 1]. Default 0.9.
    pub beta: f64,
    pub limits: Limits,
    /// X, optional.
    pub state_box: Option<StateBox>,
    /// X_f, optional.
    pub terminal_box: Option<StateBox>,
    pub reinit: ReinitPolicy,
    pub solver: SqpSettings,
    pub max_failures: u32,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for TbnmpcParams {
    fn default() -> Self {
        Self {
            variant: crate::control::variant::Variant::Improved,
            horizon: 10,
            dt: 0.2,
            nominal: Weights::new([1.0, 1.0, 1.3], [1.0, 1.0]),
            ancillary: Weights::new([1.0, 1.0, 1.3], [1.0, 1.0]),
            alpha: 0.9,
            beta: 0.9,
            limits: Limits::default(),
            state_box: None,
            terminal_box: None,
            reinit: ReinitPolicy::default(),
            solver: SqpSettings::default(),
            max_failures: 3,
        }
    }
}

impl TbnmpcParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        validate_common(self.horizon, self.dt, &self.limits, &self.solver)?;
        self.nominal.validate("nominal.")?;
        self.ancillary.validate("ancillary.")?;
        check::unit_interval("alpha", self.alpha)?;
        check::unit_interval("beta", self.beta)?;
        validate_box("state_box", &self.state_box)?;
        validate_box("terminal_box", &self.terminal_box)?;
        self.reinit.validate()
    }
}

/// Builds the ancillary OCP data: track the nominal plan from the estimate
/// under the full input box.
pub(crate) fn ancillary_data(core: &MpcCore, state: &Pose, nominal: (&[Vector3<f64>], &[Vector2<f64>]), limits: &Limits) -> OcpData {
    let x0 = Vector3::new(state.x, state.y, state.theta);
    let u_max = Vector2::new(limits.v_max, limits.w_max);
    OcpData::new(core.sqp.structure(), x0, nominal.0.to_vec(), nominal.1.to_vec(), u_max)
}

/// The ancillary problem's preparation phase, once the next nominal plan
/// is solved: shift the ancillary plan and linearise it around that nominal
/// plan from the predicted state (as [`crate::control::nmpc::Nmpc`] prepares).
pub(crate) fn prepare_ancillary(core: &mut MpcCore, nominal: (&[Vector3<f64>], &[Vector2<f64>]), limits: &Limits) {
    let Some(x) = core.shift_and_predict() else { return };
    let data = ancillary_data(core, &Pose::new(x[0], x[1], x[2]), nominal, limits);
    core.prepare(&data);
}

/// Writes V = βU into the nominal problem (Eq. 36).
fn tightened_inputs(limits: &Limits, beta: f64) -> impl FnOnce(&mut OcpData) {
    let v_max = Vector2::new(limits.v_max, limits.w_max) * beta;
    move |d| d.input_bounds.iter_mut().for_each(|b| *b = (-v_max, v_max))
}

/// The TBNMPC controller.
pub struct Tbnmpc {
    p: TbnmpcParams,
    nominal: NominalPlanner,
    ancillary: MpcCore,
}

impl Tbnmpc {
    pub fn new(p: TbnmpcParams) -> Self {
        let nominal_ocp = OcpStructure {
            horizon: p.horizon,
            dt: p.dt,
            cost: p.nominal.cost(),
            state_box: p.state_box.map(|b| b.scaled(p.alpha)),
            terminal_box: p.terminal_box.map(|b| b.scaled(p.alpha)),
        };
        let nominal = NominalPlanner::new(nominal_ocp, p.solver, p.max_failures, p.reinit);
        let ancillary = MpcCore::new(
            OcpStructure { horizon: p.horizon, dt: p.dt, cost: p.ancillary.cost(), state_box: p.state_box, terminal_box: p.terminal_box },
            p.solver,
            p.max_failures,
        );
        Self { p, nominal, ancillary }
    }

    /// The nominal plan in force.
    pub fn nominal_plan(&self) -> (&[Vector3<f64>], &[Vector2<f64>]) {
        self.nominal.plan()
    }
}

impl Controller for Tbnmpc {
    fn name(&self) -> &'static str {
        "tbnmpc"
    }

    fn step(&mut self, t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        let started = Instant::now();
        if !inputs_valid(state, reference, self.p.horizon + 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let nom = self.nominal.step(t, state, reference, tightened_inputs(&self.p.limits, self.p.beta));
        if nom.outcome.status == ControlStatus::SafeStop {
            return ControlOutput::stop(ControlStatus::SafeStop);
        }
        let data = ancillary_data(&self.ancillary, state, self.nominal.plan(), &self.p.limits);
        let anc = self.ancillary.solve(&data);
        let mut diagnostics = diagnostics_from(&[&nom.outcome, &anc], started, self.ancillary.failures());
        diagnostics.nominal = Some(Pose::new(nom.z0[0], nom.z0[1], nom.z0[2]));
        diagnostics.reinitialised = nom.reinitialised;
        let command = self.p.limits.enforce(Twist::new(anc.u0[0], anc.u0[1]));
        ControlOutput { command, diagnostics }
    }

    /// Both phases ahead: the next nominal solve (it needs no measurement),
    /// then the ancillary problem's linearisation around its plan.
    fn prepare(&mut self, next_reference: &ReferenceWindow) {
        let Some(t) = next_reference.first().map(|s| s.t) else { return };
        self.nominal.prepare(t, next_reference, tightened_inputs(&self.p.limits, self.p.beta));
        if self.nominal.is_prepared() {
            prepare_ancillary(&mut self.ancillary, self.nominal.plan(), &self.p.limits);
        }
    }

    fn reset(&mut self) {
        self.nominal.reset();
        self.ancillary.reset();
    }

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
