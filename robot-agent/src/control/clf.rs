//! Control-Lyapunov-function controller, Section 4.3 (Kanayama et al.).
//!
//! ```text
//! V  = ½x_e² + ½y_e² + (1 − cos θ_e)/K_y                     (15)
//! v  = v_r cos θ_e + K_x x_e                                  (17)
//! ω  = ω_r + K_y v_r y_e + K_θ sin θ_e                        (18)
//! V̇  = −K_x x_e² − K_θ sin² θ_e / K_y ≤ 0         (19, as derived here)
//! ```
//! **Two corrections to the printed derivation.** Eq. (16) has the sign of
//! its last two terms flipped: with θ̇_e = ω_r − ω from Eq. (6) the
//! derivative of (1 − cos θ_e)/K_y is sin θ_e (ω_r − ω)/K_y. And Eq. (19)'s
//! factor v_r on the heading term belongs to Kanayama's original law
//! ω = ω_r + v_r(K_y y_e + K_θ sin θ_e); with Eq. (18) as printed (K_θ not
//! multiplied by v_r), substituting (17)–(18) into the corrected (16) gives
//! V̇ = −K_x x_e² − K_θ sin² θ_e / K_y. We implement the law of Eq. (18) as
//! printed, whose V̇ is negative semi-definite even at v_r = 0.
//! [`lyapunov`] and [`lyapunov_rate`] expose Eq. (15) and this V̇ for tests.

use crate::control::check::{self, ParamError};
use crate::control::pd::validate_limits;
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Diagnostics, Limits};
use crate::geometry::{Pose, Twist};
use crate::reference::ReferenceWindow;
use crate::tracking::TrackingError;
use serde::{Deserialize, Serialize};

/// CLF gains, Table 1.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClfParams {
    /// K_x = 1
    pub k_x: f64,
    /// K_y = 0.7
    pub k_y: f64,
    /// K_θ = 0.9
    pub k_theta: f64,
    pub limits: Limits,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for ClfParams {
    fn default() -> Self {
        Self { variant: crate::control::variant::Variant::Improved, k_x: 1.0, k_y: 0.7, k_theta: 0.9, limits: Limits::default() }
    }
}

impl ClfParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        check::positive("k_x", self.k_x)?;
        check::positive("k_y", self.k_y)?;
        check::positive("k_theta", self.k_theta)?;
        validate_limits(&self.limits)
    }
}

/// Eq. (15).
pub fn lyapunov(e: &TrackingError, k_y: f64) -> f64 {
    0.5 * e.x * e.x + 0.5 * e.y * e.y + (1.0 - e.theta.cos()) / k_y
}

/// V̇ under the unsaturated law of Eqs. (17)–(18) (see the module doc for
/// why there is no v_r factor).
pub fn lyapunov_rate(e: &TrackingError, p: &ClfParams) -> f64 {
    -p.k_x * e.x * e.x - p.k_theta * e.theta.sin().powi(2) / p.k_y
}

/// The CLF controller.
pub struct Clf {
    p: ClfParams,
}

impl Clf {
    pub fn new(p: ClfParams) -> Self {
        Self { p }
    }

    /// Eqs. (17)–(18), unsaturated.
    pub fn law(&self, e: &TrackingError, u_r: &Twist) -> Twist {
        Twist::new(u_r.v * e.theta.cos() + self.p.k_x * e.x, u_r.omega + self.p.k_y * u_r.v * e.y + self.p.k_theta * e.theta.sin())
    }
}

impl Controller for Clf {
    fn name(&self) -> &'static str {
        "clf"
    }

    fn step(&mut self, _t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        if !inputs_valid(state, reference, 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let r = reference.samples[0];
        let e = TrackingError::between(state, &r.pose());
        let command = self.p.limits.enforce(self.law(&e, &r.twist()));
        ControlOutput { command, diagnostics: Diagnostics::closed_form() }
    }

    fn reset(&mut self) {}

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
