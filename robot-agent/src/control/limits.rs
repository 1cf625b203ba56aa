//! Command limits |v| ≤ v_max, |ω| ≤ ω_max (the paper saturates at 1 m/s and
//! 1 rad/s), and the final guard every controller applies to its output.

use super::check::ParamError;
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

    /// Refuses a box wider than `platform`'s, the most the robot can do
    /// (`sim::PlatformParams::body_limits`): a command limit above it is
    /// a typo (5000 m/s), not a tuning, on a real robot. The error names
    /// the limit.
    pub fn within(&self, platform: &Limits) -> Result<(), ParamError> {
        for (name, v, max, unit) in [("limits.v_max", self.v_max, platform.v_max, "m/s"), ("limits.w_max", self.w_max, platform.w_max, "rad/s")] {
            if v > max {
                return Err(ParamError::Invalid {
                    name: name.into(),
                    message: format!("{v} {unit} is above what the platform can do, {max:.2} {unit} (docs/plant.md)"),
                });
            }
        }
        Ok(())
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
    fn a_box_above_the_platform_is_refused_by_name() {
        let platform = Limits { v_max: 2.2, w_max: 6.6 };
        assert!(Limits::default().within(&platform).is_ok());
        let e = Limits { v_max: 5000.0, w_max: 1.0 }.within(&platform).unwrap_err();
        assert!(e.to_string().contains("limits.v_max") && e.to_string().contains("2.20 m/s"), "{e}");
        let e = Limits { v_max: 1.0, w_max: 7.0 }.within(&platform).unwrap_err();
        assert!(e.to_string().contains("limits.w_max"), "{e}");
    }

    #[test]
    fn enforce_saturates_and_kills_nan() {
        let l = Limits::default();
        assert_eq!(l.enforce(Twist::new(3.0, -2.0)), Twist::new(1.0, -1.0));
        assert_eq!(l.enforce(Twist::new(f64::NAN, f64::INFINITY)), Twist::new(0.0, 0.0));
    }
}
