//! The NMPC's solutions match an independent solver: CasADi + IPOPT on the
//! same problems (`scripts/casadi_ocp.py fixture`, committed as
//! `fixtures/ocp_ipopt.jsonl`). Every Rust cost must be within 1e-6
//! (relative) of IPOPT's or lower, with the input bounds respected and the
//! dynamics satisfied; for both QP forms.

use aros_agent::cli::ocp::{handle_line, parse_request, OcpLine};
use aros_agent::geometry::{Pose, Twist};
use aros_agent::model::rk4_step;
use aros_agent::ocp::QpForm;
use serde_json::Value;

fn fixture() -> Vec<Value> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ocp_ipopt.jsonl");
    let text = std::fs::read_to_string(path).expect("fixtures/ocp_ipopt.jsonl is committed");
    text.lines().filter(|l| !l.trim().is_empty()).map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn fixture_covers_active_bounds_and_wrapped_headings() {
    let fx = fixture();
    assert!(fx.len() >= 50);
    let active = fx
        .iter()
        .filter(|f| {
            let vmax = f["request"]["limits"]["v_max"].as_f64().unwrap();
            f["ipopt"]["inputs"].as_array().unwrap().iter().any(|u| (u[0].as_f64().unwrap().abs() - vmax).abs() < 1e-6)
        })
        .count();
    assert!(active >= 5, "only {active} problems have an active speed bound");
    let wrapped = fx.iter().filter(|f| f["request"]["reference"]["states"][0][2].as_f64().unwrap().abs() > 4.0).count();
    assert!(wrapped >= 10, "only {wrapped} problems carry extra turns in the reference heading");
}

#[test]
fn ocp_command_matches_ipopt() {
    for (i, f) in fixture().iter().enumerate() {
        let req = serde_json::to_string(&f["request"]).unwrap();
        let OcpLine::Solved(sol) = handle_line(&req) else { panic!("problem {i}: refused") };
        let ipopt = f["ipopt"]["cost"].as_f64().unwrap();
        assert!(sol.status == "converged", "problem {i}: status {}", sol.status);
        let rel = (sol.cost - ipopt) / ipopt.abs().max(1e-12);
        assert!(rel <= 1e-6, "problem {i}: cost {} vs IPOPT {ipopt} (relative {rel:e})", sol.cost);
        let parsed = parse_request(&req).unwrap();
        for u in &sol.inputs {
            assert!(u[0].abs() <= parsed.limits.v_max + 1e-9 && u[1].abs() <= parsed.limits.w_max + 1e-9, "problem {i}: {u:?}");
        }
        assert!((sol.states[0][0] - parsed.state[0]).abs() < 1e-9 && (sol.states[0][2] - parsed.state[2]).abs() < 1e-9);
        for k in 0..parsed.horizon {
            let next = rk4_step(&Pose::from_array(sol.states[k]), &Twist::from_array(sol.inputs[k]), parsed.dt);
            let d = (next.x - sol.states[k + 1][0]).abs().max((next.y - sol.states[k + 1][1]).abs()).max((next.theta - sol.states[k + 1][2]).abs());
            assert!(d < 1e-8, "problem {i}: defect {d} at interval {k}");
        }
    }
}

#[test]
fn sparse_and_condensed_qps_agree_with_ipopt() {
    use aros_agent::control::nmpc::references_from_window;
    use aros_agent::ocp::{OcpData, OcpStructure, QpSettings, SqpMode, SqpSettings, SqpSolver};
    use aros_agent::reference::{ReferenceSample, ReferenceWindow};
    use nalgebra::{Vector2, Vector3};
    for form in [QpForm::Sparse, QpForm::Condensed] {
        for (i, f) in fixture().iter().enumerate() {
            let r = parse_request(&serde_json::to_string(&f["request"]).unwrap()).unwrap();
            let n = r.horizon;
            let w = ReferenceWindow::new(
                (0..=n)
                    .map(|k| {
                        let s = r.reference.states[k];
                        let u = if k < n { r.reference.inputs[k] } else { [0.0; 2] };
                        ReferenceSample { t: 0.0, x: s[0], y: s[1], theta: s[2], v: u[0], omega: u[1] }
                    })
                    .collect(),
            );
            let (xr, ur) = references_from_window(&w, n, r.state[2]);
            let st = OcpStructure { horizon: n, dt: r.dt, cost: r.weights.cost(), state_box: None, terminal_box: None };
            let settings = SqpSettings {
                mode: SqpMode::Converged,
                max_iterations: 100,
                step_tolerance: 1e-10,
                qp_form: form,
                qp: QpSettings { tol_gap: 1e-10, tol_feas: 1e-10, exact_tol: 1e-10, ..Default::default() },
                ..SqpSettings::default()
            };
            let data = OcpData::new(&st, Vector3::from(r.state), xr, ur, Vector2::new(r.limits.v_max, r.limits.w_max));
            let mut sqp = SqpSolver::new(st, settings);
            let res = sqp.solve(&data);
            let ipopt = f["ipopt"]["cost"].as_f64().unwrap();
            assert!((res.cost - ipopt) / ipopt <= 1e-6, "{form:?} problem {i}: {} vs {ipopt}", res.cost);
            assert!(res.max_defect < 1e-8, "{form:?} problem {i}: defect {}", res.max_defect);
        }
    }
}
