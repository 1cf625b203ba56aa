//! Reference samples and the N+1-sample window a controller looks at.
//!
//! A path planner (or the `ocp` command) produces time-parameterised samples
//! `(t, x_r, y_r, θ_r, v_r, ω_r)`. The controllers read a window of N+1 of
//! them spaced by the control period T. Headings inside a window are
//! unwrapped next to the robot's continuous heading ([`ReferenceWindow::unwrapped_near`])
//! so that nothing downstream ever sees a ±π jump.

use crate::geometry::{unwrap_near, Pose, Twist};
use serde::{Deserialize, Serialize};

/// One reference sample: where the robot should be at time `t`, and the
/// feed-forward velocities that keep it on the path.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReferenceSample {
    /// Time [s].
    pub t: f64,
    /// Reference x_r [m].
    pub x: f64,
    /// Reference y_r [m].
    pub y: f64,
    /// Reference heading θ_r [rad]; any multiple of 2π is accepted.
    pub theta: f64,
    /// Reference forward speed v_r [m/s].
    pub v: f64,
    /// Reference yaw rate ω_r [rad/s].
    pub omega: f64,
}

impl ReferenceSample {
    pub fn pose(&self) -> Pose {
        Pose::new(self.x, self.y, self.theta)
    }

    pub fn twist(&self) -> Twist {
        Twist::new(self.v, self.omega)
    }

    pub fn is_finite(&self) -> bool {
        [self.t, self.x, self.y, self.theta, self.v, self.omega].iter().all(|v| v.is_finite())
    }
}

/// N+1 reference samples starting at the current time, spaced by the control
/// period. Sample 0 is "now"; sample k is k·T ahead.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReferenceWindow {
    pub samples: Vec<ReferenceSample>,
}

impl ReferenceWindow {
    pub fn new(samples: Vec<ReferenceSample>) -> Self {
        Self { samples }
    }

    /// Number of intervals N (one less than the number of samples).
    pub fn horizon(&self) -> usize {
        self.samples.len().saturating_sub(1)
    }

    /// The current sample, if any.
    pub fn first(&self) -> Option<&ReferenceSample> {
        self.samples.first()
    }

    pub fn is_finite(&self) -> bool {
        self.samples.iter().all(ReferenceSample::is_finite)
    }

    /// A copy whose headings are continuous and start next to `theta`:
    /// sample 0 is unwrapped next to `theta`, each later one next to its
    /// predecessor.
    pub fn unwrapped_near(&self, theta: f64) -> ReferenceWindow {
        let mut prev = theta;
        let samples = self
            .samples
            .iter()
            .map(|s| {
                let th = unwrap_near(s.theta, prev);
                prev = th;
                ReferenceSample { theta: th, ..*s }
            })
            .collect();
        ReferenceWindow { samples }
    }
}

/// Anything that yields a reference sample for any time.
pub trait Trajectory {
    /// The sample at time `t` [s].
    fn sample(&self, t: f64) -> ReferenceSample;

    /// The window of `n + 1` samples `t, t + dt, …, t + n·dt`.
    fn window(&self, t: f64, n: usize, dt: f64) -> ReferenceWindow {
        ReferenceWindow::new((0..=n).map(|k| self.sample(t + k as f64 * dt)).collect())
    }
}
