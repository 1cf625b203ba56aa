//! The tube controllers' nominal NMPC runs on its own prediction and sees
//! the measured state only through the documented re-initialisation policy.

use aros_agent::control::{build_default, ControlStatus};
use aros_agent::geometry::{Pose, Twist};
use aros_agent::model::rk4_step;
use aros_agent::reference::Trajectory;
use aros_agent::trajectories::Circle;

/// A plant that realises only 85 % of the commanded speed and 80 % of the
/// yaw rate (slip), so the real state drifts from the nominal one.
fn slipping(pose: &Pose, u: &Twist) -> Pose {
    rk4_step(pose, &Twist::new(0.85 * u.v, 0.8 * u.omega), 0.2)
}

#[test]
fn nominal_state_is_its_own_prediction_and_the_tube_holds() {
    for name in ["tbnmpc", "mpsmc"] {
        let mut c = build_default(name).unwrap();
        let circle = Circle { radius: 2.0, speed: 0.5 };
        let mut pose = Pose::new(0.0, 0.2, 0.1);
        let mut prev_nominal: Option<(Pose, Twist)> = None;
        let mut reinits = 0;
        let mut max_gap: f64 = 0.0;
        for k in 0..150 {
            let t = k as f64 * 0.2;
            let out = c.step(t, &pose, &circle.window(t, 10, 0.2));
            let d = out.diagnostics;
            assert!(d.status.is_nominal(), "{name}: {:?}", d.status);
            let z = d.nominal.expect("tube controllers report the nominal state");
            if d.reinitialised {
                reinits += 1;
                assert_eq!(z, pose, "{name}: re-initialisation uses the estimate");
            } else if let Some((zp, _)) = prev_nominal {
                // Not re-initialised: z moved on from the previous z, whatever the robot did.
                assert!(z.distance_to(&zp) < 0.25, "{name}: nominal jumped");
                assert_ne!(z, pose);
            }
            max_gap = max_gap.max(z.distance_to(&pose));
            prev_nominal = Some((z, out.command));
            pose = slipping(&pose, &out.command);
        }
        assert_eq!(reinits, 1, "{name}: only the first step should re-initialise under mild slip");
        assert!(max_gap > 0.005, "{name}: the slip must separate robot and nominal ({max_gap})");
        assert!(max_gap < 0.5, "{name}: the ancillary keeps the robot in the tube ({max_gap})");
    }
}

#[test]
fn leaving_the_tube_reinitialises_the_nominal() {
    for name in ["tbnmpc", "mpsmc"] {
        let mut c = build_default(name).unwrap();
        let circle = Circle { radius: 2.0, speed: 0.5 };
        let mut pose = Pose::new(0.0, 0.0, 0.0);
        for k in 0..40 {
            let t = k as f64 * 0.2;
            if k == 20 {
                pose.y += 1.0; // kidnapped by a metre
            }
            let out = c.step(t, &pose, &circle.window(t, 10, 0.2));
            assert_eq!(out.diagnostics.reinitialised, k == 0 || k == 20, "{name} at step {k}");
            assert_ne!(out.diagnostics.status, ControlStatus::SafeStop);
            pose = rk4_step(&pose, &out.command, 0.2);
        }
    }
}
