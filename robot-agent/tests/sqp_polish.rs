//! The SQP's polish and active-set hot start change no answer: on random
//! OCPs (input bounds active or not, headings anywhere), the default solver
//! (loose Clarabel, polished steps, hot-started later QPs) reaches the same
//! optimum as Clarabel alone at tight tolerances, and says how each QP was
//! answered.

use aros_agent::control::nmpc::{references_from_window, NmpcParams};
use aros_agent::ocp::{OcpData, OcpStructure, QpSettings, SqpSettings, SqpSolver, SqpStatus};
use aros_agent::reference::{ReferenceSample, ReferenceWindow};
use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;

const N: usize = 10;

fn problem(x0: [f64; 3], v: f64, w: f64, th: f64) -> (OcpStructure, OcpData) {
    let mut s = Vec::new();
    let (mut x, mut y, mut t) = (0.0, 0.0, th);
    for k in 0..=N {
        s.push(ReferenceSample { t: k as f64 * 0.2, x, y, theta: t, v, omega: w });
        x += 0.2 * v * t.cos();
        y += 0.2 * v * t.sin();
        t += 0.2 * w;
    }
    let window = ReferenceWindow::new(s);
    let (xr, ur) = references_from_window(&window, N, x0[2]);
    let st = OcpStructure { horizon: N, dt: 0.2, cost: NmpcParams::default().weights.cost(), state_box: None, terminal_box: None };
    let data = OcpData::new(&st, Vector3::from(x0), xr, ur, Vector2::new(1.0, 1.0));
    (st, data)
}

fn reference_settings() -> SqpSettings {
    SqpSettings {
        max_iterations: 100,
        step_tolerance: 1e-10,
        polish: false,
        active_set_hot_start: false,
        hot_start_first_qp: false,
        box_qp_iterations: 0,
        qp: QpSettings { tol_gap: 1e-10, tol_feas: 1e-10, exact_tol: 1e-10, equilibrate: true, iterative_refinement: true, ..QpSettings::default() },
        ..SqpSettings::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn polished_hot_started_sqp_reaches_clarabels_optimum(
        dx in -1.0f64..1.0, dy in -1.0f64..1.0, dth in -1.5f64..1.5,
        v in -1.4f64..1.4, w in -1.4f64..1.4, th in -10.0f64..10.0,
    ) {
        let (st, data) = problem([dx, dy, th + dth], v, w, th);
        // Gauss–Newton converges linearly: from 1 m and 1 rad off some cases
        // take 80+ iterations (whichever QP solver answers), so the cap is
        // the reference's, not the closed loop's.
        let mut ours = SqpSolver::new(st.clone(), SqpSettings { step_tolerance: 1e-9, max_iterations: 200, ..SqpSettings::default() });
        let mut reference = SqpSolver::new(st, reference_settings());
        let a = ours.solve(&data);
        let b = reference.solve(&data);
        prop_assert_eq!(b.status, SqpStatus::Converged);
        prop_assert_eq!(a.status, SqpStatus::Converged, "{:?}", a);
        prop_assert!((a.cost - b.cost).abs() <= 1e-7 * b.cost.max(1.0), "cost {} vs {}", a.cost, b.cost);
        for (ua, ub) in ours.inputs().iter().zip(reference.inputs()) {
            prop_assert!((ua - ub).amax() < 1e-4, "{ua:?} vs {ub:?}");
            prop_assert!(ua.amax() <= 1.0 + 1e-9, "input bound broken: {ua:?}");
        }
        prop_assert_eq!(b.active_set_qps + b.polished_qps, 0, "the reference uses Clarabel alone");
        prop_assert!(a.active_set_qps < a.iterations, "the first QP always goes to Clarabel");
    }
}

#[test]
fn later_qps_of_a_step_are_hot_started_and_the_first_goes_to_the_box_qp_solver() {
    let (st, data) = problem([0.2, -0.1, 0.1], 0.6, 0.3, 0.0);
    let mut sqp = SqpSolver::new(st.clone(), SqpSettings::default());
    let r = sqp.solve(&data);
    assert_eq!(r.status, SqpStatus::Converged);
    assert!(r.iterations >= 2, "{r:?}");
    assert_eq!((r.box_qps, r.polished_qps), (1, 0), "{r:?}");
    assert_eq!(r.active_set_qps, r.iterations - 1, "{r:?}");
    // Without the box-QP solver the first QP is Clarabel's, polished, and
    // the answer is the same.
    let mut clarabel_first = SqpSolver::new(st, SqpSettings { box_qp_iterations: 0, ..SqpSettings::default() });
    let c = clarabel_first.solve(&data);
    assert_eq!((c.box_qps, c.polished_qps), (0, 1), "{c:?}");
    assert!((c.cost - r.cost).abs() <= 1e-12 * r.cost, "{} vs {}", c.cost, r.cost);
    for (a, b) in sqp.inputs().iter().zip(clarabel_first.inputs()) {
        assert!((a - b).amax() < 1e-9, "{a:?} vs {b:?}");
    }
}

/// The default hot start of each step's first QP gives the same commands
/// as the Clarabel-only path in closed loop (every QP to Clarabel, no hot
/// start at all), and most steps then need no Clarabel solve.
#[test]
fn hot_starting_the_first_qp_changes_no_command() {
    use aros_agent::control::{build, ControllerParams};
    use aros_agent::geometry::Pose;
    use aros_agent::model::rk4_step;
    use aros_agent::reference::Trajectory;
    use aros_agent::trajectories::FigureEight;
    let mut clarabel_only = NmpcParams::default();
    clarabel_only.solver.hot_start_first_qp = false;
    clarabel_only.solver.active_set_hot_start = false;
    assert!(NmpcParams::default().solver.hot_start_first_qp, "on by default");
    let mut a = build(&ControllerParams::Nmpc(clarabel_only)).unwrap();
    let mut b = build(&ControllerParams::Nmpc(NmpcParams::default())).unwrap();
    let traj = FigureEight { size: 3.0, rate: 0.1 };
    let mut pose = Pose::new(0.0, 0.5, 0.3);
    let mut without_clarabel = 0;
    for k in 0..300 {
        let t = k as f64 * 0.2;
        let w = traj.window(t, N, 0.2);
        let (ca, cb) = (a.step(t, &pose, &w), b.step(t, &pose, &w));
        assert!(
            (ca.command.v - cb.command.v).abs() < 1e-6 && (ca.command.omega - cb.command.omega).abs() < 1e-6,
            "step {k}: {:?} vs {:?}",
            ca.command,
            cb.command
        );
        without_clarabel += usize::from(cb.diagnostics.qp_iterations == 0);
        pose = rk4_step(&pose, &ca.command, 0.2);
    }
    assert!(without_clarabel > 200, "only {without_clarabel} of 300 steps skipped Clarabel");
}

/// In closed loop on the figure-eight (from a 0.5 m / 0.3 rad offset, so
/// bounds are active at first), the loose first solve's active set almost
/// always verifies; the few that do not are solved again tight, and every
/// step converges to the same plan as Clarabel alone at 1e-10.
#[test]
fn loose_solves_are_retried_tight_only_when_their_active_set_fails() {
    // The Clarabel path itself: no box-QP solver in front of it.
    let clarabel = SqpSettings { box_qp_iterations: 0, ..SqpSettings::default() };
    let (qps, retried) = closed_loop_with(clarabel);
    assert!(retried * 20 < qps, "{retried} of {qps} QPs needed the tight re-solve");
    // A first solve cut off after one interior-point iteration fails; the
    // tight retry answers it, and the plans are still Clarabel-at-1e-10's.
    let mut sloppy = clarabel;
    sloppy.qp.max_iter = 1;
    let (_, retried) = closed_loop_with(sloppy);
    assert!(retried > 0, "the retry path was never taken");
}

fn closed_loop_with(settings: SqpSettings) -> (u32, u32) {
    use aros_agent::geometry::{Pose, Twist};
    use aros_agent::model::rk4_step;
    use aros_agent::reference::Trajectory;
    use aros_agent::trajectories::FigureEight;
    let traj = FigureEight { size: 3.0, rate: 0.1 };
    let st = OcpStructure { horizon: N, dt: 0.2, cost: NmpcParams::default().weights.cost(), state_box: None, terminal_box: None };
    let mut ours = SqpSolver::new(st.clone(), settings);
    let mut pose = Pose::new(0.0, 0.5, 0.3);
    let (mut qps, mut retried, mut polished_or_hot) = (0, 0, 0);
    for k in 0..300 {
        let w = traj.window(k as f64 * 0.2, N, 0.2);
        let (xr, ur) = references_from_window(&w, N, pose.theta);
        let data = OcpData::new(&st, Vector3::new(pose.x, pose.y, pose.theta), xr, ur, Vector2::new(1.0, 1.0));
        let a = ours.solve(&data);
        assert_eq!(a.status, SqpStatus::Converged, "step {k}: {a:?}");
        qps += a.iterations;
        retried += a.retried_qps;
        polished_or_hot += a.polished_qps + a.active_set_qps + a.box_qps;
        if k % 25 == 0 {
            let mut reference = SqpSolver::new(st.clone(), reference_settings());
            let b = reference.solve(&data);
            assert!((a.cost - b.cost).abs() <= 1e-7 * b.cost.max(1.0), "step {k}: cost {} vs {}", a.cost, b.cost);
        }
        let u = ours.inputs()[0];
        pose = rk4_step(&pose, &Twist::new(u[0], u[1]), 0.2);
        ours.shift();
    }
    eprintln!("{qps} QPs: {polished_or_hot} polished, hot-started or box-QP-solved, {retried} retried tight");
    assert_eq!(polished_or_hot + retried, qps, "every QP is polished, hot-started, box-QP-solved or retried");
    (qps, retried)
}

/// With state boxes too: an NMPC whose y box binds at the figure-eight's
/// extremes gives the Clarabel-only path's commands to 1e-6 with the default
/// hot start, and the shifted box rows let steps skip Clarabel.
#[test]
fn hot_starting_with_active_state_boxes_changes_no_command() {
    use aros_agent::control::{build, ControllerParams};
    use aros_agent::geometry::Pose;
    use aros_agent::model::rk4_step;
    use aros_agent::ocp::StateBox;
    use aros_agent::reference::Trajectory;
    use aros_agent::trajectories::FigureEight;
    let boxed = NmpcParams { state_box: Some(StateBox { y: Some([-1.2, 1.2]), ..Default::default() }), ..NmpcParams::default() };
    let mut clarabel_only = boxed.clone();
    clarabel_only.solver.hot_start_first_qp = false;
    clarabel_only.solver.active_set_hot_start = false;
    let mut a = build(&ControllerParams::Nmpc(clarabel_only)).unwrap();
    let mut b = build(&ControllerParams::Nmpc(boxed)).unwrap();
    let traj = FigureEight { size: 3.0, rate: 0.1 };
    let mut pose = Pose::new(0.0, 0.5, 0.3);
    let (mut without_clarabel, mut at_box) = (0, 0);
    for k in 0..300 {
        let t = k as f64 * 0.2;
        let w = traj.window(t, N, 0.2);
        let (ca, cb) = (a.step(t, &pose, &w), b.step(t, &pose, &w));
        assert!(
            (ca.command.v - cb.command.v).abs() < 1e-6 && (ca.command.omega - cb.command.omega).abs() < 1e-6,
            "step {k}: {:?} vs {:?}",
            ca.command,
            cb.command
        );
        without_clarabel += usize::from(cb.diagnostics.qp_iterations == 0);
        pose = rk4_step(&pose, &ca.command, 0.2);
        at_box += usize::from(pose.y.abs() > 1.15);
        assert!(pose.y.abs() <= 1.2 + 0.05, "step {k}: y {} outside the box", pose.y);
    }
    assert!(at_box > 10, "the box was reached in only {at_box} steps");
    assert!(without_clarabel > 150, "only {without_clarabel} of 300 steps skipped Clarabel");
}

/// Preparing each next step between ticks (RTI's preparation phase) changes
/// no command: the prepared linearisation is the one the step would make.
/// A window other than the prepared one only costs the preparation.
#[test]
fn preparing_between_steps_changes_no_command() {
    use aros_agent::control::mpsmc::MpsmcParams;
    use aros_agent::control::tbnmpc::TbnmpcParams;
    use aros_agent::control::{build, ControllerParams};
    use aros_agent::geometry::Pose;
    use aros_agent::model::rk4_step;
    use aros_agent::reference::Trajectory;
    use aros_agent::trajectories::FigureEight;
    let mut cases = Vec::new();
    for mode in [aros_agent::ocp::SqpMode::Converged, aros_agent::ocp::SqpMode::RealTimeIteration] {
        let mut p = NmpcParams::default();
        p.solver.mode = mode;
        cases.push((format!("nmpc {mode:?}"), ControllerParams::Nmpc(p)));
    }
    // TBNMPC and MPSMC prepare the whole nominal solve and the ancillary
    // linearisation; a step that does not come as prepared undoes it.
    cases.push(("tbnmpc".into(), ControllerParams::Tbnmpc(TbnmpcParams::default())));
    cases.push(("mpsmc".into(), ControllerParams::Mpsmc(MpsmcParams::default())));
    for (name, params) in cases {
        let mut a = build(&params).unwrap();
        let mut b = build(&params).unwrap();
        let traj = FigureEight { size: 3.0, rate: 0.1 };
        let other = FigureEight { size: 3.3, rate: 0.1 };
        let mut pose = Pose::new(0.0, 0.5, 0.3);
        for k in 0..200 {
            let t = k as f64 * 0.2;
            let w = traj.window(t, N, 0.2);
            let (ca, cb) = (a.step(t, &pose, &w), b.step(t, &pose, &w));
            assert_eq!(ca.command, cb.command, "{name} step {k}");
            assert!(a.limits().contains(&ca.command), "{name} step {k}: {:?}", ca.command);
            // b prepares for the next window; every tenth time for a wrong
            // one at the right time, every 25th for another time.
            let t1 = (k + 1) as f64 * 0.2;
            let next = match k {
                _ if k % 25 == 24 => traj.window(t + 7.0, N, 0.2),
                _ if k % 10 == 9 => other.window(t1, N, 0.2),
                _ => traj.window(t1, N, 0.2),
            };
            b.prepare(&next);
            pose = rk4_step(&pose, &ca.command, 0.2);
            // A push off the tube now and then: the nominal re-initialises.
            if k % 37 == 36 {
                pose.y += 0.8;
            }
        }
    }
}
/// The controllers report how converged their plan is: the NMPC's merit and
/// residuals in its diagnostics, none for a closed-form law.
#[test]
fn diagnostics_carry_the_merit_and_residuals() {
    use aros_agent::control::{build, ControllerParams};
    use aros_agent::geometry::Pose;
    use aros_agent::reference::Trajectory;
    use aros_agent::trajectories::FigureEight;
    let traj = FigureEight { size: 3.0, rate: 0.1 };
    let w = traj.window(0.0, N, 0.2);
    let mut nmpc = build(&ControllerParams::Nmpc(NmpcParams::default())).unwrap();
    let out = nmpc.step(0.0, &Pose::new(0.0, 0.5, 0.3), &w);
    let c = out.diagnostics.convergence.expect("an OCP's convergence");
    assert!(c.primal_residual < 1e-6 && c.dual_residual < 1e-4, "{c:?}");
    assert!(c.merit.is_finite() && (c.merit - out.diagnostics.cost.unwrap()).abs() < 1e-6, "merit {} cost {:?}", c.merit, out.diagnostics.cost);
    let mut pd = aros_agent::control::build_default("pd").unwrap();
    assert!(pd.step(0.0, &Pose::new(0.0, 0.5, 0.3), &w).diagnostics.convergence.is_none());
}
