//! Sliding mode controller, Section 4.4: surfaces of Eq. (20), the reaching
//! law of Eq. (25) with the boundary layer of Eq. (29), and the laws (30)–(31).
//!
//! ```text
//! v = P₁s₁ + Q₁ sat(s₁/Φ₁) + y_e ω + v_r cos θ_e                              (30)
//! ω = [P₂s₂ + Q₂ sat(s₂/Φ₂) + ω_r(1 + (λ_θ/2)σ) + λ_y v_r sin θ_e /(2(1+y_e²))]
//!     / [(1 + (λ_θ/2)σ) + λ_y x_e /(2(1+y_e²))]                               (31)
//! ```
//! **Choices where the paper is ambiguous:**
//! * *Q and P of Table 1.* Eq. (25) writes the reaching law ṡ = −P s − Q sign(s)
//!   while Eq. (28) swaps the letters. We follow Eq. (25), the law the
//!   controller of Eqs. (30)–(31) is built from: **P = [0.5, 0.1] is the
//!   proportional rate** and **Q = diag[0.1, 0.1] the switching gain**.
//! * *The sign(θ_e) term of Eqs. (24) and (31).* Differentiating the term
//!   (λ_θ/2)|θ_e| sign(y_e) of Eq. (20) gives (λ_θ/2) sign(θ_e) sign(y_e) θ̇_e
//!   (away from y_e = 0), so the derivation supports σ = sign(θ_e)·sign(y_e),
//!   not sign(θ_e) alone. We use σ.
//! * *The denominator of Eq. (31).* With λ_θ ≤ 1 its first part is ≥ 1/2,
//!   but λ_y x_e/(2(1+y_e²)) can drive it to zero or below for a robot far
//!   ahead of its reference (x_e ≲ −1 m). Below `min_denominator` (default
//!   0.25) it is held at that value: the sign never flips and ω stays bounded.
//! * *Boundary layer Φ* is not in Table 1; default Φ = [0.05 m, 0.05 rad].

use crate::control::check::{self, ParamError};
use crate::control::pd::validate_limits;
use crate::control::{inputs_valid, ControlOutput, ControlStatus, Controller, Diagnostics, Limits};
use crate::geometry::{Pose, Twist};
use crate::reference::ReferenceWindow;
use crate::sliding::{sat, sign, SlidingSurface};
use crate::tracking::TrackingError;
use serde::{Deserialize, Serialize};

/// SMC parameters, Table 1.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcParams {
    /// λ_y = 0.6, in (0, 1].
    pub lambda_y: f64,
    /// λ_θ = 0.9, in (0, 1].
    pub lambda_theta: f64,
    /// Proportional reaching rates P = [P₁, P₂] = [0.5, 0.1] (Eq. 25).
    pub p: [f64; 2],
    /// Switching gains Q = diag[Q₁, Q₂] = [0.1, 0.1] (Eq. 25).
    pub q: [f64; 2],
    /// Boundary-layer thickness Φ = [Φ₁, Φ₂] of Eq. (29). Default [0.05, 0.05].
    pub phi: [f64; 2],
    /// Lower bound of the Eq. (31) denominator. Default 0.25.
    pub min_denominator: f64,
    pub limits: Limits,
    /// Paper or improved (see `control::variant`); default improved.
    pub variant: crate::control::variant::Variant,
}

impl Default for SmcParams {
    fn default() -> Self {
        Self {
            variant: crate::control::variant::Variant::Improved,
            lambda_y: 0.6,
            lambda_theta: 0.9,
            p: [0.5, 0.1],
            q: [0.1, 0.1],
            phi: [0.05, 0.05],
            min_denominator: 0.25,
            limits: Limits::default(),
        }
    }
}

impl SmcParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        check::unit_interval("lambda_y", self.lambda_y)?;
        check::unit_interval("lambda_theta", self.lambda_theta)?;
        for i in 0..2 {
            check::non_negative(&format!("p[{i}]"), self.p[i])?;
            check::non_negative(&format!("q[{i}]"), self.q[i])?;
            check::positive(&format!("phi[{i}]"), self.phi[i])?;
        }
        check::positive("min_denominator", self.min_denominator)?;
        validate_limits(&self.limits)
    }

    pub fn surface(&self) -> SlidingSurface {
        SlidingSurface { lambda_y: self.lambda_y, lambda_theta: self.lambda_theta }
    }
}

/// Result of the SMC law: command and surfaces.
#[derive(Debug, Clone, Copy)]
pub struct SmcLaw {
    pub command: Twist,
    pub surfaces: [f64; 2],
}

/// The guarded denominator of Eq. (31), `(1 + (λ_θ/2)σ) + λ_y x_e/(2(1+y_e²))`.
pub fn omega_denominator(e: &TrackingError, lambda_y: f64, lambda_theta: f64, min: f64) -> f64 {
    let sigma = sign(e.theta) * sign(e.y);
    let d = 1.0 + 0.5 * lambda_theta * sigma + lambda_y * e.x / (2.0 * (1.0 + e.y * e.y));
    d.max(min)
}

/// Eqs. (30)–(31); ω is saturated to the limits, v is not.
pub fn smc_law(p: &SmcParams, e: &TrackingError, u_r: &Twist) -> SmcLaw {
    let s = p.surface().eval(e);
    let sigma = sign(e.theta) * sign(e.y);
    let ky = 2.0 * (1.0 + e.y * e.y);
    let num = p.p[1] * s[1] + p.q[1] * sat(s[1], p.phi[1]) + u_r.omega * (1.0 + 0.5 * p.lambda_theta * sigma) + p.lambda_y * u_r.v * e.theta.sin() / ky;
    // ω is saturated before it enters Eq. (30): ẋ_e depends on the ω actually applied.
    let omega = (num / omega_denominator(e, p.lambda_y, p.lambda_theta, p.min_denominator)).clamp(-p.limits.w_max, p.limits.w_max);
    let v = p.p[0] * s[0] + p.q[0] * sat(s[0], p.phi[0]) + e.y * omega + u_r.v * e.theta.cos();
    SmcLaw { command: Twist::new(v, omega), surfaces: s }
}

/// The SMC controller.
pub struct Smc {
    p: SmcParams,
}

impl Smc {
    pub fn new(p: SmcParams) -> Self {
        Self { p }
    }
}

impl Controller for Smc {
    fn name(&self) -> &'static str {
        "smc"
    }

    fn step(&mut self, _t: f64, state: &Pose, reference: &ReferenceWindow) -> ControlOutput {
        if !inputs_valid(state, reference, 1) {
            return ControlOutput::stop(ControlStatus::InvalidInput);
        }
        let r = reference.samples[0];
        let e = TrackingError::between(state, &r.pose());
        let law = smc_law(&self.p, &e, &r.twist());
        let mut diagnostics = Diagnostics::closed_form();
        diagnostics.surfaces = Some(law.surfaces);
        ControlOutput { command: self.p.limits.enforce(law.command), diagnostics }
    }

    fn reset(&mut self) {}

    fn limits(&self) -> Limits {
        self.p.limits
    }
}
