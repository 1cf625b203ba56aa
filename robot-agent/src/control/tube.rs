//! The nominal open-loop NMPC shared by TBNMPC (Section 4.6) and MPSMC
//! (Section 4.7), after Mayne et al. (2011).
//!
//! The nominal problem (Eqs. 34–36) runs on the undisturbed model with
//! tightened constraints. Its initial state is its own previous prediction,
//! z_0(t_k) = z*_1(t_{k−1}): after start-up it does not see the measured
//! state. **Re-initialisation policy** (documented choice): z_0 is reset to
//! the estimate q̂ when
//! * there is no nominal trajectory yet (first step, or after `reset`),
//! * the estimate has left the tube: ‖p̂ − p_z‖ > `reinit_position` [m] or
//!   |wrap(θ̂ − θ_z)| > `reinit_heading` [rad],
//! * the call time is not one period after the last (|Δt − T| > T/2), so
//!   the prediction no longer refers to "now",
//! * the nominal solver has safe-stopped.
//!
//! **Preparation** (acados' RTI phases, [`NominalPlanner::prepare`]): unless
//! it is re-initialised, the nominal problem does not depend on the
//! measurement at all: z_0 is the last prediction and the references and
//! tightened bounds depend only on time. So the whole nominal solve for the
//! next step runs between control ticks, and the step itself only checks
//! the tube and solves the ancillary problem. A step whose time or window
//! is not the prepared one, or that re-initialises, solves as if nothing had
//! been prepared.

use crate::control::check::{self, ParamError};
use crate::control::nmpc::{references_from_window, CoreMemory, CoreOutcome, MpcCore};
use crate::geometry::{wrap_angle, Pose};
use crate::ocp::{OcpData, OcpStructure, SqpSettings};
use crate::reference::ReferenceWindow;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// When the nominal state is re-initialised from the estimate.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReinitPolicy {
    /// Position tube radius [m]. Default 0.5.
    pub reinit_position: f64,
    /// Heading tube half-width [rad]. Default 0.5.
    pub reinit_heading: f64,
}

impl Default for ReinitPolicy {
    fn default() -> Self {
        Self { reinit_position: 0.5, reinit_heading: 0.5 }
    }
}

impl ReinitPolicy {
    pub fn validate(&self) -> Result<(), ParamError> {
        check::positive("reinit.reinit_position", self.reinit_position)?;
        check::positive("reinit.reinit_heading", self.reinit_heading)
    }
}

/// The nominal trajectory planner.
pub struct NominalPlanner {
    pub core: MpcCore,
    policy: ReinitPolicy,
    dt: f64,
    next_z: Option<Vector3<f64>>,
    last_t: Option<f64>,
    prepared: Option<Prepared>,
}

/// A nominal solve done ahead of its step, for the step at `t` with `reference`.
struct Prepared {
    t: f64,
    reference: ReferenceWindow,
    outcome: CoreOutcome,
    /// The core before the solve, for a step that comes otherwise.
    before: CoreMemory,
}

/// One nominal step's outcome.
pub struct NominalOutcome {
    pub outcome: CoreOutcome,
    /// z_0 used for this step.
    pub z0: Vector3<f64>,
    pub reinitialised: bool,
}

impl NominalPlanner {
    pub fn new(structure: OcpStructure, solver: SqpSettings, max_failures: u32, policy: ReinitPolicy) -> Self {
        let dt = structure.dt;
        Self { core: MpcCore::new(structure, solver, max_failures), policy, dt, next_z: None, last_t: None, prepared: None }
    }

    pub fn reset(&mut self) {
        self.core.reset();
        self.next_z = None;
        self.last_t = None;
        self.prepared = None;
    }

    /// A call at `t` comes one period after the last one.
    fn on_time(&self, t: f64) -> bool {
        self.last_t.is_some_and(|lt| ((t - lt) - self.dt).abs() <= 0.5 * self.dt)
    }

    /// Solves the nominal OCP from `z0` for `reference`, with the tightened
    /// bounds `bounds` writes.
    fn solve_from(&mut self, z0: Vector3<f64>, reference: &ReferenceWindow, bounds: impl FnOnce(&mut OcpData)) -> CoreOutcome {
        let n = self.core.sqp.structure().horizon;
        let (xr, ur) = references_from_window(reference, n, z0[2]);
        let mut data = OcpData::new(self.core.sqp.structure(), z0, xr, ur, Vector2::zeros());
        bounds(&mut data);
        self.core.solve(&data)
    }

    /// The preparation phase for the step at `t` with `reference`: solves
    /// that step's nominal OCP now, from the last prediction. Nothing is
    /// prepared when the step would re-initialise whatever the estimate
    /// (no prediction, or `t` not one period on).
    pub fn prepare(&mut self, t: f64, reference: &ReferenceWindow, bounds: impl FnOnce(&mut OcpData)) {
        self.prepared = None;
        let Some(z) = self.next_z else { return };
        if !self.on_time(t) || reference.samples.len() <= self.core.sqp.structure().horizon || !reference.is_finite() {
            return;
        }
        let before = self.core.checkpoint();
        let outcome = self.solve_from(z, reference, bounds);
        self.prepared = Some(Prepared { t, reference: reference.clone(), outcome, before });
    }

    /// Nominal states z*_0..z*_N and inputs v*_0..v*_{N−1} of the plan in force.
    pub fn plan(&self) -> (&[Vector3<f64>], &[Vector2<f64>]) {
        (self.core.sqp.states(), self.core.sqp.inputs())
    }

    /// A nominal solve for the next step is ready.
    pub fn is_prepared(&self) -> bool {
        self.prepared.is_some()
    }

    /// Chooses z_0 (prediction or re-initialisation) and solves the nominal OCP.
    /// `bounds` fills the tightened constraint values into the data.
    pub fn step(&mut self, t: f64, state: &Pose, reference: &ReferenceWindow, bounds: impl FnOnce(&mut OcpData)) -> NominalOutcome {
        let q = Vector3::new(state.x, state.y, state.theta);
        let on_time = self.on_time(t);
        let keep = self
            .next_z
            .filter(|z| on_time && (q.xy() - z.xy()).norm() <= self.policy.reinit_position && wrap_angle(q[2] - z[2]).abs() <= self.policy.reinit_heading);
        let prepared = match self.prepared.take() {
            Some(p) if keep.is_some() && p.t == t && p.reference == *reference => Some(p.outcome),
            Some(p) => {
                // Prepared for another step: undo it.
                self.core.restore(&p.before);
                None
            }
            None => None,
        };
        let (z0, reinit, outcome) = match (keep, prepared) {
            // The prepared solve is this step's.
            (Some(z), Some(outcome)) => (z, false, outcome),
            (Some(z), None) => (z, false, self.solve_from(z, reference, bounds)),
            (None, _) => {
                self.core.reset();
                (q, true, self.solve_from(q, reference, bounds))
            }
        };
        self.last_t = Some(t);
        self.next_z = match outcome.status {
            crate::control::ControlStatus::SafeStop => None,
            _ => Some(self.core.sqp.states()[1]),
        };
        NominalOutcome { outcome, z0, reinitialised: reinit }
    }
}
