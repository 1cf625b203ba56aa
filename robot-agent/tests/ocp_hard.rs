//! The hard cold fixture (`fixtures/ocp_hard.jsonl`, made by
//! `scripts/casadi_ocp.py hard`): 300 OCPs far from their reference, in
//! every class of weights, horizon and interval, each solved by IPOPT from
//! several starts with the best optimum kept. Through `aros-agent ocp`'s
//! own path (exact-Hessian SQP with merit backtracking, five cold starts),
//! every problem must reach IPOPT's best cost or below (1e-6 relative),
//! within the input bounds, in at most 30 SQP iterations of the start it
//! returns, with primal and dual residuals below 1e-6. All 300 do.

use aros_agent::cli::ocp::{handle_line, OcpLine};
use serde_json::Value;

const MAX_ITERATIONS: u32 = 30;

#[test]
fn every_hard_cold_problem_reaches_ipopts_best_cost_within_30_iterations() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ocp_hard.jsonl")).unwrap();
    let mut failures = Vec::new();
    let (mut n, mut iters) = (0, Vec::new());
    for (i, line) in text.lines().enumerate() {
        let row: Value = serde_json::from_str(line).unwrap();
        let req = row["request"].to_string();
        let best = row["ipopt"]["cost"].as_f64().unwrap();
        let (vmax, wmax) = (row["request"]["limits"]["v_max"].as_f64().unwrap(), row["request"]["limits"]["w_max"].as_f64().unwrap());
        let OcpLine::Solved(s) = handle_line(&req) else { panic!("problem {i} refused") };
        n += 1;
        iters.push(s.iterations);
        let in_bounds = s.inputs.iter().all(|u| u[0].abs() <= vmax + 1e-9 && u[1].abs() <= wmax + 1e-9);
        let cost_ok = s.cost <= best * (1.0 + 1e-6) + 1e-12;
        let residuals_ok = s.primal_residual <= 1e-6 && s.dual_residual <= 1e-6;
        let ok = cost_ok && in_bounds && residuals_ok && s.iterations <= MAX_ITERATIONS;
        if !ok {
            failures.push(format!(
                "{i} {}: cost {:.9} vs IPOPT {best:.9} ({:+.2e} rel), {} iterations, {}, residuals {:.1e}/{:.1e}",
                row["class"],
                s.cost,
                s.cost / best - 1.0,
                s.iterations,
                s.status,
                s.primal_residual,
                s.dual_residual
            ));
        }
    }
    iters.sort_unstable();
    eprintln!("{n} problems: iterations median {}, p90 {}, max {}", iters[n / 2], iters[n * 9 / 10], iters[n - 1]);
    assert!(failures.is_empty(), "{} of {n} problems fail:\n{}", failures.len(), failures.join("\n"));
}

mod random_cold_problems {
    //! Random cold problems of the fixture's classes (fixed seed, so a run is
    //! repeatable): each must converge within the bounds, with residuals
    //! below 1e-6, at a cost no higher than an independent oracle's: the
    //! Gauss–Newton SQP (another Hessian, hence another iteration path) from
    //! the same five starts at a tight tolerance, keeping its best.
    use aros_agent::cli::ocp::{ocp_problem, solve_request, OcpLimits, OcpReference, OcpRequest};
    use aros_agent::control::nmpc::Weights;
    use aros_agent::ocp::{ColdStart, Hessian, SqpSolver};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};
    use std::f64::consts::PI;

    fn oracle_cost(req: &OcpRequest) -> f64 {
        let (structure, mut settings, data) = ocp_problem(req);
        settings.hessian = Hessian::GaussNewton;
        settings.max_iterations = 2000;
        settings.step_tolerance = 1e-12;
        let mut sqp = SqpSolver::new(structure, settings);
        ColdStart::ALL
            .iter()
            .filter_map(|&s| {
                sqp.initialize_with(&data, s);
                let r = sqp.solve(&data);
                r.status.is_success().then_some(r.cost)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// A problem of class (weight set, N, dt, limit set, 2π wraps), the state
    /// `dist` metres off the reference at angle `ang`, heading `dth`.
    fn request((weights, n, dt, limits, wraps): (usize, usize, f64, usize, i32), (dist, ang, dth): (f64, f64, f64)) -> OcpRequest {
        let w =
            [([1.0, 1.0, 1.3], [0.5, 0.5], [1.0, 1.0, 1.3]), ([2.0, 2.0, 5.0], [0.1, 0.1], [5.0, 5.0, 10.0]), ([0.5, 0.5, 0.5], [2.0, 2.0], [2.0, 2.0, 2.0])]
                [weights];
        let (v_max, w_max) = [(1.0, 1.0), (0.6, 0.5), (0.4, 0.3)][limits];
        // A circle of radius 2 at 0.5 m/s, as in the fixture.
        let at = |t: f64| {
            let th = 0.25 * t;
            [2.0 * th.sin(), 2.0 * (1.0 - th.cos()), th + std::f64::consts::TAU * wraps as f64]
        };
        let states: Vec<[f64; 3]> = (0..=n).map(|k| at(k as f64 * dt)).collect();
        let s0 = states[0];
        OcpRequest {
            horizon: n,
            dt,
            weights: Weights { q: w.0, r: w.1, p: Some(w.2) },
            limits: OcpLimits { v_max, w_max },
            state: [s0[0] + dist * ang.cos(), s0[1] + dist * ang.sin(), dth],
            reference: OcpReference { states, inputs: vec![[0.5, 0.25]; n] },
        }
    }

    proptest! {
        #![proptest_config(Config { cases: 24, rng_seed: RngSeed::Fixed(20261215), failure_persistence: None, ..Config::default() })]
        #[test]
        fn a_random_cold_problem_converges_at_the_oracles_cost_or_below(
            weights in 0usize..3, long in any::<bool>(), fine in any::<bool>(),
            dist in 0.5..4.0f64, ang in -PI..PI, dth in -PI..PI, limits in 0usize..3, wraps in -1i32..2,
        ) {
            let req = request((weights, if long { 20 } else { 10 }, if fine { 0.1 } else { 0.2 }, limits, wraps), (dist, ang, dth));
            let s = solve_request(&req);
            prop_assert_eq!(s.status.as_str(), "converged");
            prop_assert!(s.primal_residual <= 1e-6 && s.dual_residual <= 1e-6, "residuals {} {}", s.primal_residual, s.dual_residual);
            prop_assert!(s.inputs.iter().all(|u| u[0].abs() <= req.limits.v_max + 1e-9 && u[1].abs() <= req.limits.w_max + 1e-9));
            let oracle = oracle_cost(&req);
            prop_assert!(s.cost <= oracle * (1.0 + 1e-6) + 1e-12, "cost {} vs the oracle's {oracle}", s.cost);
        }
    }
}
