//! Planar geometry types with units, and the heading conventions every other
//! module relies on.
//!
//! Frames follow REP-103/REP-105: x forward, y left, yaw counter-clockwise,
//! poses expressed in the `map` frame. Heading θ is kept *continuous*: it is
//! never wrapped when integrated, so a robot that turns twice has θ ≈ 4π.
//! Only error terms are wrapped (with [`wrap_angle`]), and references are
//! brought next to the current heading with [`unwrap_near`]. This is the fix
//! the MPC community converged on for the ±π discontinuity.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A planar pose in the `map` frame: position in metres, heading in radians
/// (continuous, counter-clockwise from the x axis).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// x position [m].
    pub x: f64,
    /// y position [m].
    pub y: f64,
    /// Heading θ [rad], continuous (not wrapped).
    pub theta: f64,
}

impl Pose {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.theta]
    }

    pub fn from_array(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// Euclidean distance between the positions [m].
    pub fn distance_to(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// A body-frame velocity command or measurement, `(v, ω)` of Eq. (3):
/// forward speed [m/s] and yaw rate [rad/s]. It is what the motors take.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear (forward) velocity v_x [m/s].
    pub v: f64,
    /// Angular velocity ω [rad/s], counter-clockwise positive.
    pub omega: f64,
}

impl Twist {
    pub const ZERO: Twist = Twist { v: 0.0, omega: 0.0 };

    pub const fn new(v: f64, omega: f64) -> Self {
        Self { v, omega }
    }

    pub fn to_array(self) -> [f64; 2] {
        [self.v, self.omega]
    }

    pub fn from_array(a: [f64; 2]) -> Self {
        Self::new(a[0], a[1])
    }

    pub fn is_finite(&self) -> bool {
        self.v.is_finite() && self.omega.is_finite()
    }
}

/// Wraps an angle to [-π, π).
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    // rem_euclid can return 2π for tiny negative inputs through rounding.
    if w >= PI {
        w - 2.0 * PI
    } else {
        w
    }
}

/// Returns `angle + 2πk` for the integer k that puts it closest to `near`.
/// Used to unwrap a reference heading next to the current (continuous) heading.
pub fn unwrap_near(angle: f64, near: f64) -> f64 {
    near + wrap_angle(angle - near)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn wrap_is_in_range_at_the_seams() {
        for a in [PI, -PI, 3.0 * PI, -3.0 * PI, 0.0, 1e-17, -1e-17] {
            let w = wrap_angle(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
        }
        assert!((wrap_angle(PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn unwrap_near_is_close_and_equivalent(a in -100.0f64..100.0, near in -100.0f64..100.0) {
            let u = unwrap_near(a, near);
            prop_assert!((u - near).abs() <= PI + 1e-9);
            prop_assert!(wrap_angle(u - a).abs() < 1e-9);
        }
    }
}
