//! The sliding surfaces of Eq. (20), shared by the SMC (Section 4.4) and the
//! MPSMC's ancillary OCP (Section 4.7).
//!
//! ```text
//! s1 = x_e
//! s2 = θ_e + (λ_y/2)·atan(y_e) + (λ_θ/2)·|θ_e|·sign(y_e)
//! ```
//! The SMC evaluates them exactly. Inside an optimisation the kinks of
//! `|·|` and `sign` would break the Gauss–Newton linearisation, so
//! [`SlidingSurface::smooth`] uses
//! `|a| ≈ √(a² + ε_a²) − ε_a` and `sign(b) ≈ tanh(b/ε_s)`, with exact
//! derivatives of those approximations.

use crate::tracking::TrackingError;
use nalgebra::{Matrix2x3, Vector2};
use serde::{Deserialize, Serialize};

/// `sign` as in Eq. (26), with sign(0) = 0.
pub fn sign(a: f64) -> f64 {
    if a > 0.0 {
        1.0
    } else if a < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The saturation of Eq. (29): `sat(s/Φ)`.
pub fn sat(s: f64, phi: f64) -> f64 {
    (s / phi).clamp(-1.0, 1.0)
}

/// Widths of the smooth approximations used inside the MPSMC's OCP.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Smoothing {
    /// ε_s [m] in sign(y_e) ≈ tanh(y_e/ε_s). Default 0.02 m.
    pub sign_width: f64,
    /// ε_a [rad] in |θ_e| ≈ √(θ_e² + ε_a²) − ε_a. Default 0.01 rad.
    pub abs_width: f64,
}

impl Default for Smoothing {
    fn default() -> Self {
        Self { sign_width: 0.02, abs_width: 0.01 }
    }
}

/// The surface gains λ_y, λ_θ ∈ (0, 1] of Eq. (20).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlidingSurface {
    pub lambda_y: f64,
    pub lambda_theta: f64,
}

impl SlidingSurface {
    /// Eq. (20), exact.
    pub fn eval(&self, e: &TrackingError) -> [f64; 2] {
        [e.x, e.theta + 0.5 * self.lambda_y * e.y.atan() + 0.5 * self.lambda_theta * e.theta.abs() * sign(e.y)]
    }

    /// Eq. (20) with smooth sign and |·|, and ∂s/∂(x_e, y_e, θ_e).
    pub fn smooth(&self, e: &TrackingError, sm: &Smoothing) -> (Vector2<f64>, Matrix2x3<f64>) {
        let ea = sm.abs_width;
        let r = (e.theta * e.theta + ea * ea).sqrt();
        let abs = r - ea;
        let dabs = e.theta / r;
        let th = (e.y / sm.sign_width).tanh();
        let dsign = (1.0 - th * th) / sm.sign_width;
        let s2 = e.theta + 0.5 * self.lambda_y * e.y.atan() + 0.5 * self.lambda_theta * abs * th;
        let ds2_dy = 0.5 * self.lambda_y / (1.0 + e.y * e.y) + 0.5 * self.lambda_theta * abs * dsign;
        let ds2_dth = 1.0 + 0.5 * self.lambda_theta * dabs * th;
        let jac = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, ds2_dy, ds2_dth);
        (Vector2::new(e.x, s2), jac)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_surface_approaches_the_exact_one_away_from_kinks() {
        let s = SlidingSurface { lambda_y: 0.6, lambda_theta: 0.7 };
        let e = TrackingError { x: 0.2, y: 0.4, theta: -0.3 };
        let (sm, _) = s.smooth(&e, &Smoothing { sign_width: 1e-4, abs_width: 1e-6 });
        let ex = s.eval(&e);
        assert!((sm[0] - ex[0]).abs() < 1e-9 && (sm[1] - ex[1]).abs() < 1e-5);
    }

    #[test]
    fn smooth_jacobian_matches_finite_differences() {
        let s = SlidingSurface { lambda_y: 0.6, lambda_theta: 0.7 };
        let sm = Smoothing::default();
        let e = TrackingError { x: 0.1, y: 0.015, theta: 0.004 };
        let (_, j) = s.smooth(&e, &sm);
        let h = 1e-7;
        let f = |e: TrackingError| s.smooth(&e, &sm).0;
        let dy = (f(TrackingError { y: e.y + h, ..e }) - f(TrackingError { y: e.y - h, ..e })) / (2.0 * h);
        let dt = (f(TrackingError { theta: e.theta + h, ..e }) - f(TrackingError { theta: e.theta - h, ..e })) / (2.0 * h);
        assert!((dy[1] - j[(1, 1)]).abs() < 1e-5);
        assert!((dt[1] - j[(1, 2)]).abs() < 1e-5);
    }
}
