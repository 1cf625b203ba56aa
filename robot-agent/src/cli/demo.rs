//! `aros-agent demo`: every controller (or one) in closed loop on the nominal
//! model, from an initial offset, on a line, a circle or a figure-eight.
//! Prints, per controller, the final position and heading errors, the worst
//! command, the solver status counts and the per-step time.

use crate::closed_loop::{run_closed_loop, LoopSample};
use crate::control::{build_default, ControllerKind, ParamError};
use crate::geometry::Pose;
use crate::metrics::median_p99;
use crate::reference::Trajectory;
use crate::trajectories::{Circle, FigureEight, Line};
use serde::Serialize;

/// The named test trajectories.
pub fn trajectory_by_name(name: &str) -> Result<Box<dyn Trajectory>, crate::names::UnknownName> {
    match name {
        "line" => Ok(Box::new(Line { speed: 0.5, heading: 0.0 })),
        "circle" => Ok(Box::new(Circle { radius: 2.0, speed: 0.5 })),
        "figure8" | "figure-eight" => Ok(Box::new(FigureEight { size: 3.0, rate: 0.1 })),
        other => Err(crate::names::UnknownName::new("trajectory", other, "line, circle or figure8")),
    }
}

/// Summary of one closed-loop run.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    pub controller: String,
    pub final_position_error_m: f64,
    pub final_heading_error_rad: f64,
    pub max_abs_v: f64,
    pub max_abs_omega: f64,
    pub non_nominal_steps: usize,
    pub median_step_us: f64,
    pub p99_step_us: f64,
}

pub fn summarize(name: &str, trace: &[LoopSample]) -> DemoSummary {
    let last = trace.last().expect("a run has at least one step");
    let (med, p99) = median_p99(trace.iter().map(|s| s.output.diagnostics.solve_time_us).collect());
    DemoSummary {
        controller: name.to_string(),
        final_position_error_m: last.error.position_norm(),
        final_heading_error_rad: last.error.theta.abs(),
        max_abs_v: trace.iter().map(|s| s.output.command.v.abs()).fold(0.0, f64::max),
        max_abs_omega: trace.iter().map(|s| s.output.command.omega.abs()).fold(0.0, f64::max),
        non_nominal_steps: trace.iter().filter(|s| !s.output.diagnostics.status.is_nominal()).count(),
        median_step_us: med,
        p99_step_us: p99,
    }
}

/// Runs the demo for the given controllers.
/// Why a demo could not run.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Trajectory(#[from] crate::names::UnknownName),
    #[error(transparent)]
    Param(#[from] ParamError),
}

pub fn run_demo(controllers: &[ControllerKind], trajectory: &str, duration: f64, offset: Pose) -> Result<Vec<DemoSummary>, DemoError> {
    let traj = trajectory_by_name(trajectory)?;
    controllers
        .iter()
        .map(|k| {
            let mut c = build_default(k.name())?;
            let trace = run_closed_loop(c.as_mut(), traj.as_ref(), offset, 0.2, 10, duration, 10);
            Ok(summarize(k.name(), &trace))
        })
        .collect()
}
