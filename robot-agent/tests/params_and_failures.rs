//! Parameter validation names the parameter; solver failures fall back to
//! the shifted plan, then stop, and say so.

use aros_agent::control::nmpc::NmpcParams;
use aros_agent::control::{build, ControlStatus, ControllerKind, ControllerParams, ParamError};
use aros_agent::geometry::{Pose, Twist};
use aros_agent::ocp::StateBox;
use aros_agent::reference::Trajectory;
use aros_agent::trajectories::Line;
use serde_json::json;

fn refused(kind: &str, overrides: serde_json::Value) -> String {
    let k: ControllerKind = kind.parse().unwrap();
    match ControllerParams::from_json(k, &overrides) {
        Err(e) => e.to_string(),
        Ok(p) => panic!("{kind} accepted {overrides}: {p:?}"),
    }
}

#[test]
fn table1_defaults_are_the_papers() {
    let pd = ControllerParams::from_json(ControllerKind::Pd, &json!({})).unwrap();
    let v = serde_json::to_value(&pd).unwrap();
    assert_eq!(v["k_px"], 0.8);
    assert_eq!(v["k_py"], 0.3);
    assert_eq!(v["k_ptheta"], 0.6);
    assert_eq!(v["k_dx"], 0.1);
    assert_eq!(v["k_dtheta"], 0.1);
    let v = serde_json::to_value(ControllerParams::from_json(ControllerKind::Clf, &json!(null)).unwrap()).unwrap();
    assert_eq!((v["k_x"].as_f64(), v["k_y"].as_f64(), v["k_theta"].as_f64()), (Some(1.0), Some(0.7), Some(0.9)));
    let v = serde_json::to_value(ControllerParams::from_json(ControllerKind::Smc, &json!({})).unwrap()).unwrap();
    assert_eq!(v["lambda_y"], 0.6);
    assert_eq!(v["lambda_theta"], 0.9);
    assert_eq!(v["q"], json!([0.1, 0.1]));
    assert_eq!(v["p"], json!([0.5, 0.1]));
    let v = serde_json::to_value(ControllerParams::from_json(ControllerKind::Nmpc, &json!({})).unwrap()).unwrap();
    assert_eq!(v["weights"]["q"], json!([1.0, 1.0, 1.3]));
    assert_eq!(v["weights"]["r"], json!([0.5, 0.5]));
    assert_eq!((v["horizon"].as_u64(), v["dt"].as_f64()), (Some(10), Some(0.2)));
    let v = serde_json::to_value(ControllerParams::from_json(ControllerKind::Tbnmpc, &json!({})).unwrap()).unwrap();
    assert_eq!(v["nominal"]["q"], json!([1.0, 1.0, 1.3]));
    assert_eq!(v["ancillary"]["r"], json!([1.0, 1.0]));
    let v = serde_json::to_value(ControllerParams::from_json(ControllerKind::Mpsmc, &json!({})).unwrap()).unwrap();
    assert_eq!(v["f_aux"], json!([1.0, 1.0]));
    assert_eq!(v["r_aux"], json!([1.0, 1.0]));
    assert_eq!((v["lambda_y"].as_f64(), v["lambda_theta"].as_f64()), (Some(0.6), Some(0.7)));
    for kind in ControllerKind::ALL {
        let v = serde_json::to_value(ControllerParams::default_for(kind)).unwrap();
        assert_eq!(v["limits"], json!({"v_max": 1.0, "w_max": 1.0}), "{kind}");
    }
}

#[test]
fn invalid_parameters_are_refused_by_name() {
    assert!(refused("pd", json!({"k_px": -0.8})).contains("k_px"));
    assert!(refused("clf", json!({"k_y": 0.0})).contains("k_y"));
    assert!(refused("smc", json!({"lambda_y": 1.5})).contains("lambda_y"));
    assert!(refused("smc", json!({"lambda_theta": 0.0})).contains("lambda_theta"));
    assert!(refused("smc", json!({"phi": [0.05, -1.0]})).contains("phi[1]"));
    assert!(refused("nmpc", json!({"horizon": 0})).contains("horizon"));
    assert!(refused("nmpc", json!({"weights": {"q": [1.0, 0.0, 1.3], "r": [0.5, 0.5]}})).contains("weights.q"));
    assert!(refused("nmpc", json!({"weights": {"q": [1.0, 1.0, 1.3], "r": [0.5, -0.5]}})).contains("weights.r"));
    assert!(refused("nmpc", json!({"dt": -0.2})).contains("dt"));
    assert!(refused("nmpc", json!({"limits": {"v_max": 0.0, "w_max": 1.0}})).contains("limits.v_max"));
    assert!(refused("nmpc", json!({"state_box": {"x": [2.0, 1.0]}})).contains("state_box.x"));
    assert!(refused("tbnmpc", json!({"beta": 1.2})).contains("beta"));
    assert!(refused("tbnmpc", json!({"ancillary": {"q": [1.0, 1.0, -1.0], "r": [1.0, 1.0]}})).contains("ancillary.q"));
    assert!(refused("mpsmc", json!({"f_aux": [1.0, 0.0]})).contains("f_aux"));
    assert!(refused("mpsmc", json!({"boundary_layer": {"rho": 0.0}})).contains("boundary_layer.rho"));
    // Unknown fields and wrong types are refused with serde's message,
    // named by their path.
    assert!(refused("pd", json!({"kp": 1.0})).contains("kp"));
    assert!(refused("nmpc", json!({"horizon": "ten"})).contains("`horizon`"));
    assert!(refused("tbnmpc", json!({"nominal": {"r": [1.0]}})).contains("`nominal.r`"));
    assert!(refused("mpsmc", json!({"limits": {"v_max": 1.0, "vmax": 2.0}})).contains("`limits"));
    // Non-finite numbers cannot be written in JSON; in Rust they are refused too.
    let p = NmpcParams { dt: f64::NAN, ..Default::default() };
    match build(&ControllerParams::Nmpc(p)) {
        Err(ParamError::NotFinite { name, .. }) => assert_eq!(name, "dt"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("NaN dt accepted"),
    }
    assert!("lqr".parse::<ControllerKind>().unwrap_err().to_string().contains("lqr"));
}

#[test]
fn infeasible_qp_falls_back_to_the_shifted_plan_then_stops() {
    let line = Line { speed: 0.5, heading: 0.0 };
    // A terminal box x ≤ 3 m: feasible (the robot stops before it), until
    // the estimate jumps to x = 10 m at step 40 (a GNSS jump, a kidnapped
    // robot): no input sequence within the limits gets back into the box in
    // N·T = 2 s, so every QP from then on is infeasible.
    let p = NmpcParams { terminal_box: Some(StateBox { x: Some([-10.0, 3.0]), ..Default::default() }), ..Default::default() };
    let mut c = build(&ControllerParams::Nmpc(p.clone())).unwrap();
    let mut pose = Pose::default();
    let mut statuses = Vec::new();
    for k in 0..60 {
        let t = k as f64 * 0.2;
        let out = c.step(t, &pose, &line.window(t, 10, 0.2));
        assert!(c.limits().contains(&out.command));
        statuses.push((out.diagnostics.status, out.command, out.diagnostics.consecutive_failures));
        pose = aros_agent::model::rk4_step(&pose, &out.command, 0.2);
        if k == 39 {
            pose.x = 10.0;
        }
    }
    let first_fail = statuses.iter().position(|s| s.0 == ControlStatus::FallbackPlan).expect("never fell back");
    assert!(statuses[..first_fail].iter().all(|s| s.0.is_nominal()));
    assert_eq!(statuses[first_fail + 1].0, ControlStatus::FallbackPlan);
    assert_eq!(statuses[first_fail + 2].0, ControlStatus::SafeStop, "{:?}", &statuses[first_fail..first_fail + 3]);
    assert_eq!(statuses[first_fail + 2].1, Twist::ZERO);
    assert_eq!(statuses[first_fail + 2].2, 3);
    assert!(first_fail >= 40, "failed before the jump, at step {first_fail}");
    // Once stopped it stays stopped while the problem stays infeasible.
    assert!(statuses[first_fail + 2..].iter().all(|s| s.0 == ControlStatus::SafeStop && s.1 == Twist::ZERO));
}
