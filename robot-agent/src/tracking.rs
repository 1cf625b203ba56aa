//! The robot-frame tracking error of Eq. (5) and its rates, Eq. (6).
//!
//! ```text
//! x_e =  cos θ (x_r − x) + sin θ (y_r − y)
//! y_e = −sin θ (x_r − x) + cos θ (y_r − y)
//! θ_e = wrap(θ_r − θ)
//! ```
//! x_e is the along-track error (positive: the reference is ahead), y_e the
//! lateral error (positive: the reference is to the left), θ_e the heading
//! error. θ_e is wrapped to [−π, π); this is the only place headings are wrapped.

use crate::geometry::{wrap_angle, Pose, Twist};
use serde::{Deserialize, Serialize};

/// Tracking error in the robot frame, Eq. (5).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackingError {
    /// Along-track error x_e [m].
    pub x: f64,
    /// Lateral error y_e [m].
    pub y: f64,
    /// Heading error θ_e [rad], wrapped.
    pub theta: f64,
}

impl TrackingError {
    /// Eq. (5): the error of `reference` seen from the robot at `pose`.
    pub fn between(pose: &Pose, reference: &Pose) -> Self {
        let (s, c) = pose.theta.sin_cos();
        let dx = reference.x - pose.x;
        let dy = reference.y - pose.y;
        Self { x: c * dx + s * dy, y: -s * dx + c * dy, theta: wrap_angle(reference.theta - pose.theta) }
    }

    /// Eq. (6): the error rates under command `u` while the reference moves
    /// with `u_ref`.
    pub fn rates(&self, u: &Twist, u_ref: &Twist) -> TrackingError {
        TrackingError {
            x: self.y * u.omega - u.v + u_ref.v * self.theta.cos(),
            y: -self.x * u.omega + u_ref.v * self.theta.sin(),
            theta: u_ref.omega - u.omega,
        }
    }

    /// Position error magnitude √(x_e² + y_e²) [m].
    pub fn position_norm(&self) -> f64 {
        self.x.hypot(self.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rk4_step;

    #[test]
    fn error_is_expressed_in_the_robot_frame() {
        // Robot at origin facing +y; reference 1 m ahead of it (at y=1).
        let e = TrackingError::between(&Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2), &Pose::new(0.0, 1.0, std::f64::consts::FRAC_PI_2));
        assert!((e.x - 1.0).abs() < 1e-12 && e.y.abs() < 1e-12 && e.theta.abs() < 1e-12);
    }

    #[test]
    fn heading_error_never_breaks_at_pi() {
        let e = TrackingError::between(&Pose::new(0.0, 0.0, 3.1), &Pose::new(0.0, 0.0, -3.1));
        assert!((e.theta - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-12);
        let e = TrackingError::between(&Pose::new(0.0, 0.0, 4.0 * std::f64::consts::PI), &Pose::new(0.0, 0.0, 0.1));
        assert!((e.theta - 0.1).abs() < 1e-9);
    }

    #[test]
    fn rates_match_a_numerical_derivative_of_eq5() {
        let q = Pose::new(0.1, -0.3, 0.4);
        let r = Pose::new(0.6, 0.2, 0.7);
        let (u, ur) = (Twist::new(0.4, 0.2), Twist::new(0.5, -0.3));
        let h = 1e-5;
        let e0 = TrackingError::between(&q, &r);
        let e1 = TrackingError::between(&rk4_step(&q, &u, h), &rk4_step(&r, &ur, h));
        let d = e0.rates(&u, &ur);
        assert!(((e1.x - e0.x) / h - d.x).abs() < 1e-4);
        assert!(((e1.y - e0.y) / h - d.y).abs() < 1e-4);
        assert!(((e1.theta - e0.theta) / h - d.theta).abs() < 1e-4);
    }
}
