//! Analytic test trajectories: a straight line, a circle and a figure-eight.
//!
//! They are the references the controller acceptance tests and the benchmark
//! run on. Each returns exact feed-forward velocities, so a perfect controller
//! on the nominal model tracks them with zero error. Orchard paths with
//! T-turns are built elsewhere from the same [`ReferenceSample`] type.

use crate::reference::{ReferenceSample, Trajectory};
use serde::{Deserialize, Serialize};

/// A straight line from the origin along heading `heading` at speed `speed`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Line {
    pub speed: f64,
    pub heading: f64,
}

impl Trajectory for Line {
    fn sample(&self, t: f64) -> ReferenceSample {
        let (s, c) = self.heading.sin_cos();
        ReferenceSample { t, x: self.speed * t * c, y: self.speed * t * s, theta: self.heading, v: self.speed, omega: 0.0 }
    }
}

/// A counter-clockwise circle of `radius` centred on (0, radius), starting at
/// the origin heading along +x.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Circle {
    pub radius: f64,
    pub speed: f64,
}

impl Trajectory for Circle {
    fn sample(&self, t: f64) -> ReferenceSample {
        let w = self.speed / self.radius;
        let th = w * t;
        ReferenceSample { t, x: self.radius * th.sin(), y: self.radius * (1.0 - th.cos()), theta: th, v: self.speed, omega: w }
    }
}

/// A figure-eight (lemniscate of Gerono): x = a sin(wt), y = a sin(wt) cos(wt).
/// Heading is reported wrapped by `atan2`, deliberately: controllers must
/// cope with references that jump by 2π.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct FigureEight {
    pub size: f64,
    pub rate: f64,
}

impl Trajectory for FigureEight {
    fn sample(&self, t: f64) -> ReferenceSample {
        let (a, w) = (self.size, self.rate);
        let p = w * t;
        let x = a * p.sin();
        let y = 0.5 * a * (2.0 * p).sin();
        let dx = a * w * p.cos();
        let dy = a * w * (2.0 * p).cos();
        let ddx = -a * w * w * p.sin();
        let ddy = -2.0 * a * w * w * (2.0 * p).sin();
        let v2 = dx * dx + dy * dy;
        ReferenceSample { t, x, y, theta: dy.atan2(dx), v: v2.sqrt(), omega: (dx * ddy - dy * ddx) / v2 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_within_limits(tr: &dyn Trajectory) {
        for k in 0..2000 {
            let s = tr.sample(k as f64 * 0.1);
            assert!(s.v.abs() <= 1.0 && s.omega.abs() <= 1.0, "{s:?}");
        }
    }

    #[test]
    fn test_trajectories_respect_the_command_limits() {
        check_within_limits(&Line { speed: 0.5, heading: 0.3 });
        check_within_limits(&Circle { radius: 2.0, speed: 0.5 });
        check_within_limits(&FigureEight { size: 3.0, rate: 0.1 });
    }

    #[test]
    fn figure_eight_feedforward_is_consistent_with_positions() {
        let f = FigureEight { size: 3.0, rate: 0.1 };
        let (a, b) = (f.sample(10.0), f.sample(10.001));
        let v = a.pose().distance_to(&b.pose()) / 0.001;
        assert!((v - a.v).abs() < 1e-3);
        let dth = crate::geometry::wrap_angle(b.theta - a.theta) / 0.001;
        assert!((dth - a.omega).abs() < 1e-3);
    }
}
