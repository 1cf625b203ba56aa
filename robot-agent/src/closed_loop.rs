//! Closed-loop simulation of a controller on the nominal kinematic model.
//!
//! This is the controllers' test bench: the plant is exactly Eq. (3), the
//! controller runs every T seconds and its command is held (zero-order hold)
//! and integrated with RK4 in `substeps` sub-steps. The field simulator with
//! slip lives elsewhere; this one answers "is the controller right?".

use crate::control::{ControlOutput, Controller};
use crate::geometry::Pose;
use crate::model::rk4_step;
use crate::reference::Trajectory;
use crate::tracking::TrackingError;

/// One control period of a closed-loop run.
#[derive(Debug, Clone, Copy)]
pub struct LoopSample {
    pub t: f64,
    pub pose: Pose,
    pub error: TrackingError,
    pub output: ControlOutput,
}

/// Runs `controller` for `duration` seconds from `start`.
pub fn run_closed_loop(
    controller: &mut dyn Controller,
    trajectory: &dyn Trajectory,
    start: Pose,
    dt: f64,
    horizon: usize,
    duration: f64,
    substeps: usize,
) -> Vec<LoopSample> {
    let steps = (duration / dt).round() as usize;
    let mut pose = start;
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = k as f64 * dt;
        let window = trajectory.window(t, horizon, dt);
        let error = TrackingError::between(&pose, &window.samples[0].pose());
        let output = controller.step(t, &pose, &window);
        out.push(LoopSample { t, pose, error, output });
        let h = dt / substeps as f64;
        for _ in 0..substeps {
            pose = rk4_step(&pose, &output.command, h);
        }
    }
    out
}
