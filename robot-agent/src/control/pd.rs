//! PD controller, Section 4.2: Eq. (9) for v and Eq. (14) for ω.
//!
//! ```text
//! v = [v_r cos θ_e] + K_Px x_e + K_Dx ẋ_e                       (9)
//! ω = [ω_r] + K_Pθ θ_e + K_Py atan(y_e) + K_Dθ θ̇_e               (14)
//! ```
//! **Choices where the paper is silent:**
//! * *Feed-forward.* Eqs. (9) and (14) have no reference velocity terms, so on
//!   a reference moving at v_r the literal law settles with an along-track lag
//!   x_e = v_r/K_Px (0.6 m at 0.5 m/s). The bracketed feed-forward terms,
//!   the same ones the CLF (Eq. 17–18) and SMC (Eq. 30) carry, remove it;
//!   they are on by default (`feedforward: true`) and can be switched off
//!   for the literal law.
//! * *Derivatives.* ẋ_e and θ̇_e come from Eq. (6) evaluated with the command
//!   in force (the previous output), not from differencing noisy estimates.

use crate::control::check::{self, ParamError};
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Diagnostics, Limits};
use crate::geometry::{Pose, Twist};
use crate::reference::ReferenceWindow;
use crate::tracking::TrackingError;
use serde::{Deserialize, Serialize};

/// PD gains, Table 1.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdParams {
    /// K_Px = 0.8
    pub k_px: f64,
    /// K_Py = 0.3
    pub k_py: f64,
    /// K_Pθ = 0.6
    pub k_ptheta: f64,
    /// K_Dx = 0.1
    pub k_dx: f64,
    /// K_Dθ = 0.1
    pub k_dtheta: f64,
    /// Add v_r cos θ_e and ω_r feed-forward (default true; see module doc).
    pub feedforward: bool,
    pub limits: Limits,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for PdParams {
    fn default() -> Self {
        Self {
            variant: crate::control::variant::Variant::Improved,
            k_px: 0.8,
            k_py: 0.3,
            k_ptheta: 0.6,
            k_dx: 0.1,
            k_dtheta: 0.1,
            feedforward: true,
            limits: Limits::default(),
        }
    }
}

impl PdParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        check::non_negative("k_px", self.k_px)?;
        check::non_negative("k_py", self.k_py)?;
        check::non_negative("k_ptheta", self.k_ptheta)?;
        check::non_negative("k_dx", self.k_dx)?;
        check::non_negative("k_dtheta", self.k_dtheta)?;
        if self.variant == crate::control::variant::Variant::Paper && self.feedforward {
            return Err(ParamError::Invalid {
                name: "feedforward".into(),
                message: "the paper's PD (Eqs. 9–14) has no feed-forward; turn it off or use the improved variant".into(),
            });
        }
        validate_limits(&self.limits)
    }
}

pub(crate) fn validate_limits(l: &Limits) -> Result<(), ParamError> {
    check::positive("limits.v_max", l.v_max)?;
    check::positive("limits.w_max", l.w_max)
}

/// The PD controller.
pub struct Pd {
    p: PdParams,
    last: Twist,
}

impl Pd {
    pub fn new(p: PdParams) -> Self {
        Self { p, last: Twist::ZERO }
    }
}

impl Controller for Pd {
    fn name(&self) -> &'static str {
        "pd"
    }

    fn step(&mut self, _t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        if !inputs_valid(state, reference, 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let r = reference.samples[0];
        let e = TrackingError::between(state, &r.pose());
        let de = e.rates(&self.last, &r.twist());
        let ff = if self.p.feedforward { 1.0 } else { 0.0 };
        let v = ff * r.v * e.theta.cos() + self.p.k_px * e.x + self.p.k_dx * de.x;
        let w = ff * r.omega + self.p.k_ptheta * e.theta + self.p.k_py * e.y.atan() + self.p.k_dtheta * de.theta;
        let command = self.p.limits.enforce(Twist::new(v, w));
        self.last = command;
        ControlOutput { command, diagnostics: Diagnostics::closed_form() }
    }

    fn reset(&mut self) {
        self.last = Twist::ZERO;
    }

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
