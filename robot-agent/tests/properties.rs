//! Property tests: under random states and references, every controller's
//! command is finite and within its limits, and its status is reported.

use aros_agent::control::{build_default, ControlStatus, ControllerKind};
use aros_agent::geometry::Pose;
use aros_agent::reference::{ReferenceSample, ReferenceWindow};
use proptest::prelude::*;

fn window(x: f64, y: f64, th: f64, v: f64, w: f64, turn: f64, n: usize) -> ReferenceWindow {
    let mut s = Vec::with_capacity(n + 1);
    let (mut px, mut py, mut pth) = (x, y, th);
    for k in 0..=n {
        s.push(ReferenceSample { t: k as f64 * 0.2, x: px, y: py, theta: pth, v, omega: w });
        px += 0.2 * v * pth.cos();
        py += 0.2 * v * pth.sin();
        pth += 0.2 * w + turn;
    }
    ReferenceWindow::new(s)
}

fn arb_case() -> impl Strategy<Value = (Pose, ReferenceWindow)> {
    ((-50.0f64..50.0, -50.0f64..50.0, -20.0f64..20.0), (-50.0f64..50.0, -50.0f64..50.0, -20.0f64..20.0), (-1.5f64..1.5, -1.5f64..1.5, -0.5f64..0.5)).prop_map(
        |((x, y, th), (rx, ry, rth), (v, w, turn))| {
            // References near the robot most of the time, far away sometimes.
            let (rx, ry) = if rx.abs() < 25.0 { (x + rx / 25.0, y + ry / 25.0) } else { (rx, ry) };
            (Pose::new(x, y, th), window(rx, ry, rth, v, w, turn, 10))
        },
    )
}

fn check_all(pose: Pose, w: &ReferenceWindow, steps: usize) -> Result<(), TestCaseError> {
    for kind in ControllerKind::ALL {
        let mut c = build_default(kind.name()).unwrap();
        let limits = c.limits();
        for k in 0..steps {
            let out = c.step(k as f64 * 0.2, &pose, w);
            prop_assert!(out.command.is_finite(), "{kind}: non-finite command {:?}", out.command);
            prop_assert!(limits.contains(&out.command), "{kind}: {:?} outside {limits:?}", out.command);
            prop_assert!(out.diagnostics.solve_time_us.is_finite());
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn commands_are_finite_and_within_limits((pose, w) in arb_case()) {
        check_all(pose, &w, 3)?;
    }

    #[test]
    fn references_shifted_by_full_turns_give_the_same_command((pose, w) in arb_case(), k in -3i32..=3) {
        let shifted = ReferenceWindow::new(w.samples.iter().map(|s| ReferenceSample { theta: s.theta + 2.0 * std::f64::consts::PI * k as f64, ..*s }).collect());
        for kind in ControllerKind::ALL {
            let a = build_default(kind.name()).unwrap().step(0.0, &pose, &w);
            let b = build_default(kind.name()).unwrap().step(0.0, &pose, &shifted);
            prop_assert!((a.command.v - b.command.v).abs() < 1e-6 && (a.command.omega - b.command.omega).abs() < 1e-6,
                "{kind}: {:?} vs {:?}", a.command, b.command);
        }
    }
}

#[test]
fn non_finite_inputs_give_a_stop_never_nan() {
    let good = window(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 10);
    let mut bad = good.clone();
    bad.samples[3].x = f64::NAN;
    for kind in ControllerKind::ALL {
        let mut c = build_default(kind.name()).unwrap();
        for (pose, w) in [(Pose::new(f64::NAN, 0.0, 0.0), &good), (Pose::new(0.0, 0.0, f64::INFINITY), &good), (Pose::default(), &bad)] {
            let out = c.step(0.0, &pose, w);
            assert_eq!(out.diagnostics.status, ControlStatus::InvalidInput, "{kind}");
            assert_eq!(out.command, aros_agent::geometry::Twist::ZERO, "{kind}");
        }
        // A window shorter than N+1 is refused by the MPCs, not indexed out of bounds.
        let short = window(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 3);
        let out = c.step(0.0, &Pose::default(), &short);
        assert!(out.command.is_finite());
        if matches!(kind, ControllerKind::Nmpc | ControllerKind::Tbnmpc | ControllerKind::Mpsmc) {
            assert_eq!(out.diagnostics.status, ControlStatus::InvalidInput, "{kind}");
        }
    }
}
