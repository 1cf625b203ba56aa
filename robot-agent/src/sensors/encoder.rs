//! Wheel odometry from encoder counts.
//!
//! Encoders measure the rim: on soft ground the robot moves slower than its
//! wheels turn, and in turns it yaws slower than the wheel speed difference
//! says (the ICR expansion χ). [`WheelOdometry`] turns count differences into
//! (v, ω) with an effective track χ·B, as a skid-steer odometry node does.

use crate::geometry::Twist;

/// Cumulative encoder counts of the left and right wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncoderCounts {
    pub left: i64,
    pub right: i64,
}

/// Count differences → (v, ω).
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    counts_per_rev: f64,
    wheel_radius: f64,
    /// Effective track χ·B [m].
    pub effective_track: f64,
    last: Option<(f64, EncoderCounts)>,
}

impl WheelOdometry {
    pub fn new(counts_per_rev: f64, wheel_radius: f64, effective_track: f64) -> Self {
        Self { counts_per_rev, wheel_radius, effective_track, last: None }
    }

    /// Rim-speed odometry since the previous reading, or None on the first.
    pub fn update(&mut self, t: f64, counts: EncoderCounts) -> Option<Twist> {
        let prev = self.last.replace((t, counts));
        let (t0, c0) = prev?;
        let dt = t - t0;
        if dt <= 0.0 {
            return None;
        }
        let k = std::f64::consts::TAU * self.wheel_radius / self.counts_per_rev / dt;
        let vl = (counts.left - c0.left) as f64 * k;
        let vr = (counts.right - c0.right) as f64 * k;
        Some(Twist::new(0.5 * (vl + vr), (vr - vl) / self.effective_track))
    }
}
