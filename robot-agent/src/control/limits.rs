//! Command limits |v| ≤ v_max, |ω| ≤ ω_max (the paper saturates at 1 m/s and
//! 1 rad/s), and the final guard every controller applies to its output.

use crate::geometry::Twist;
use serde::{Deserialize, Serialize};

/// Symmetric box on the command.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Maximum |v| [m/s]. Default 1.0.
    pub v_max: f64,
    /// Maximum |ω| [rad/s]. Default 1.0.
    pub w_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { v_max: 1.0, w_max: 1.0 }
    }
}

impl Limits {
    /// Saturates a command into the box; a non-finite component becomes 0.
    /// This is the last operation of every controller.
    pub fn enforce(&self, u: Twist) -> Twist {
        let sat = |x: f64, m: f64| if x.is_finite() { x.clamp(-m, m) } else { 0.0 };
        Twist::new(sat(u.v, self.v_max), sat(u.omega, self.w_max))
    }

    pub fn contains(&self, u: &Twist) -> bool {
        u.is_finite() && u.v.abs() <= self.v_max && u.omega.abs() <= self.w_max
    }

    /// The box scaled by `factor` (used for constraint tightening).
    pub fn scaled(&self, factor: f64) -> Limits {
        Limits { v_max: self.v_max * factor, w_max: self.w_max * factor }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enforce_saturates_and_kills_nan() {
        let l = Limits::default();
        assert_eq!(l.enforce(Twist::new(3.0, -2.0)), Twist::new(1.0, -1.0));
        assert_eq!(l.enforce(Twist::new(f64::NAN, f64::INFINITY)), Twist::new(0.0, 0.0));
    }
}
