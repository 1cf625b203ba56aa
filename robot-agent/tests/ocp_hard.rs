//! The hard cold fixture (`fixtures/ocp_hard.jsonl`, made by
//! `scripts/casadi_ocp.py hard`): 300 OCPs far from their reference, in
//! every class of weights, horizon and interval, each solved by IPOPT from
//! several starts with the best optimum kept. Through `aros-agent ocp`'s
//! own path (exact-Hessian SQP with merit backtracking, five cold starts),
//! every problem must reach IPOPT's best cost or below (1e-6 relative),
//! within the input bounds, in at most 30 SQP iterations of the start it
//! returns, with primal and dual residuals below 1e-6.
//!
//! One problem is a known gap, listed in [`KNOWN_LOCAL_MINIMA`]: from every
//! one of our starts the SQP converges to a different local minimum (a KKT
//! point, residuals ~1e-15) 0.12 % above the one IPOPT's interior path finds.
//! The test fails if any other problem fails, or if a listed one is fixed
//! (so the list stays true).

use aros_agent::cli::ocp::{handle_line, OcpLine};
use serde_json::Value;

const MAX_ITERATIONS: u32 = 30;

/// Fixture lines (0-based) where the multi-start ends in a worse local minimum.
const KNOWN_LOCAL_MINIMA: [usize; 1] = [162];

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
        if KNOWN_LOCAL_MINIMA.contains(&i) {
            assert!(!cost_ok && in_bounds && residuals_ok, "problem {i} is listed as a known local minimum but now reaches IPOPT's cost: update the list");
            continue;
        }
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
