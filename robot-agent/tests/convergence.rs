//! Each of the six controllers, on the nominal model, converges to below
//! 1 cm within 30 s from a 0.5 m lateral and 0.3 rad heading offset, on a
//! straight line, a circle and a figure-eight; and keeps within its limits.

use aros_agent::closed_loop::run_closed_loop;
use aros_agent::control::{build_default, ControllerKind};
use aros_agent::geometry::Pose;
use aros_agent::reference::Trajectory;
use aros_agent::trajectories::{Circle, FigureEight, Line};

fn check(kind: ControllerKind, name: &str, traj: &dyn Trajectory, start: Pose) {
    let mut c = build_default(kind.name()).unwrap();
    let trace = run_closed_loop(c.as_mut(), traj, start, 0.2, 10, 30.0, 10);
    let initial = trace[0].error.position_norm();
    assert!(initial > 0.4, "the test must start off the path");
    // The last 2 s of the 30 s run are all below 1 cm.
    let tail = &trace[trace.len() - 10..];
    let worst = tail.iter().map(|s| s.error.position_norm()).fold(0.0, f64::max);
    assert!(worst < 0.01, "{kind} on {name}: position error {worst:.4} m after 28 s (started at {initial:.3} m)");
    let worst_th = tail.iter().map(|s| s.error.theta.abs()).fold(0.0, f64::max);
    assert!(worst_th < 0.02, "{kind} on {name}: heading error {worst_th:.4} rad after 28 s");
    let limits = c.limits();
    for s in &trace {
        assert!(limits.contains(&s.output.command), "{kind} on {name}: command {:?} outside {limits:?}", s.output.command);
        assert!(s.output.diagnostics.status.is_nominal(), "{kind} on {name}: status {:?} at t={}", s.output.diagnostics.status, s.t);
    }
}

fn all_trajectories(kind: ControllerKind) {
    let start = Pose::new(0.0, 0.5, 0.3);
    check(kind, "line", &Line { speed: 0.5, heading: 0.0 }, start);
    check(kind, "circle", &Circle { radius: 2.0, speed: 0.5 }, start);
    check(kind, "figure-eight", &FigureEight { size: 3.0, rate: 0.1 }, start);
    // The mirror image: offset to the right and heading turned the other way.
    check(kind, "line (mirrored offset)", &Line { speed: 0.5, heading: 0.0 }, Pose::new(0.0, -0.5, -0.3));
}

#[test]
fn pd_converges() {
    all_trajectories(ControllerKind::Pd);
}

#[test]
fn clf_converges() {
    all_trajectories(ControllerKind::Clf);
}

#[test]
fn smc_converges() {
    all_trajectories(ControllerKind::Smc);
}

#[test]
fn nmpc_converges() {
    all_trajectories(ControllerKind::Nmpc);
}

#[test]
fn tbnmpc_converges() {
    all_trajectories(ControllerKind::Tbnmpc);
}

#[test]
fn mpsmc_converges() {
    all_trajectories(ControllerKind::Mpsmc);
}

#[test]
fn heading_continuity_over_several_turns() {
    // Three laps of a circle: θ grows past 5π and the reference keeps
    // crossing ±π.
    for kind in ControllerKind::ALL {
        let mut c = build_default(kind.name()).unwrap();
        let circle = Circle { radius: 1.5, speed: 0.5 };
        let trace = run_closed_loop(c.as_mut(), &circle, Pose::new(0.0, 0.3, 0.2), 0.2, 10, 60.0, 5);
        let last = trace.last().unwrap();
        assert!(last.pose.theta > 5.0 * std::f64::consts::PI, "{kind}: θ should be continuous, got {}", last.pose.theta);
        let worst = trace[trace.len() - 25..].iter().map(|s| s.error.position_norm()).fold(0.0, f64::max);
        assert!(worst < 0.01, "{kind}: error {worst} after several laps");
    }
}
