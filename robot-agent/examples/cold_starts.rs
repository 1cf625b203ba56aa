//! Which cold initialization converges fastest: every start of
//! `ColdStart::ALL` on every problem of `fixtures/ocp_hard.jsonl`, with the
//! settings `aros-agent ocp` uses. Prints per start: how often it reaches
//! IPOPT's best cost (1e-6 relative), and its SQP iterations (median, p90,
//! max). `cargo run --release -p aros-agent --example cold_starts`.
use aros_agent::cli::ocp::{ocp_problem, parse_request};
use aros_agent::ocp::{ColdStart, SqpSolver};

fn main() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/ocp_hard.jsonl")).expect("the hard fixture");
    let rows: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    for start in ColdStart::ALL {
        let (mut best, mut iters) = (0, Vec::new());
        for row in &rows {
            let req = parse_request(&row["request"].to_string()).expect("a valid request");
            let (structure, settings, data) = ocp_problem(&req);
            let mut sqp = SqpSolver::new(structure, settings);
            sqp.initialize_with(&data, start);
            let r = sqp.solve(&data);
            iters.push(r.iterations);
            best += usize::from(r.status.is_success() && r.cost <= row["ipopt"]["cost"].as_f64().unwrap() * (1.0 + 1e-6));
        }
        iters.sort_unstable();
        let n = iters.len();
        println!("{start:?}: best cost in {best} of {n}; iterations median {}, p90 {}, max {}", iters[n / 2], iters[n * 9 / 10], iters[n - 1]);
    }
}
