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

use crate::control::check::{self, ParamError};
use crate::control::nmpc::{references_from_window, CoreOutcome, MpcCore};
use crate::geometry::{wrap_angle, Pose};
use crate::ocp::{OcpData, OcpStructure, SqpSettings};
use crate::reference::ReferenceWindow;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// When the nominal state is re-initialised from the estimate.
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
        Self { core: MpcCore::new(structure, solver, max_failures), policy, dt, next_z: None, last_t: None }
    }

    pub fn reset(&mut self) {
        self.core.reset();
        self.next_z = None;
        self.last_t = None;
    }

    /// Nominal states z*_0..z*_N and inputs v*_0..v*_{N−1} of the plan in force.
    pub fn plan(&self) -> (&[Vector3<f64>], &[Vector2<f64>]) {
        (self.core.sqp.states(), self.core.sqp.inputs())
    }

    /// Chooses z_0 (prediction or re-initialisation) and solves the nominal OCP.
    /// `bounds` fills the tightened constraint values into the data.
    pub fn step(&mut self, t: f64, state: &Pose, reference: &ReferenceWindow, bounds: impl FnOnce(&mut OcpData)) -> NominalOutcome {
        let q = Vector3::new(state.x, state.y, state.theta);
        let on_time = self.last_t.is_some_and(|lt| ((t - lt) - self.dt).abs() <= 0.5 * self.dt);
        let (z0, reinit) = match self.next_z {
            Some(z) if on_time && (q.xy() - z.xy()).norm() <= self.policy.reinit_position && wrap_angle(q[2] - z[2]).abs() <= self.policy.reinit_heading => {
                (z, false)
            }
            _ => (q, true),
        };
        if reinit {
            self.core.reset();
        }
        let n = self.core.sqp.structure().horizon;
        let (xr, ur) = references_from_window(reference, n, z0[2]);
        let mut data = OcpData::new(self.core.sqp.structure(), z0, xr, ur, Vector2::zeros());
        bounds(&mut data);
        let outcome = self.core.solve(&data);
        self.last_t = Some(t);
        self.next_z = match outcome.status {
            crate::control::ControlStatus::SafeStop => None,
            _ => Some(self.core.sqp.states()[1]),
        };
        NominalOutcome { outcome, z0, reinitialised: reinit }
    }
}
