//! Clarabel alone on a QP of the condensed NMPC's size (20 variables, dense
//! Hessian, 40 box rows), updated and re-solved 2000 times: the floor under
//! one SQP iteration. `cargo run --release -p aros-agent --example qptime [TOL]`
//! (tolerance, default 1e-8).
use clarabel::algebra::*;
use clarabel::solver::*;
use std::time::Instant;
fn main() {
    let tol: f64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1e-8);
    let n = 20;
    // dense SPD P, box rows
    let mut col = vec![0usize];
    let mut row = vec![];
    let mut val = vec![];
    for c in 0..n {
        for r in 0..=c {
            row.push(r);
            val.push(if r == c { 3.0 } else { 0.1 / (1.0 + (c - r) as f64) });
        }
        col.push(row.len());
    }
    let p = CscMatrix::new(n, n, col, row, val.clone());
    let mut acol = vec![0usize];
    let mut arow = vec![];
    let mut aval = vec![];
    for c in 0..n {
        arow.push(2 * c);
        aval.push(1.0);
        arow.push(2 * c + 1);
        aval.push(-1.0);
        acol.push(arow.len());
    }
    let a = CscMatrix::new(2 * n, n, acol, arow, aval.clone());
    let q: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.7).sin() * 5.0).collect();
    let b = vec![1.0; 2 * n];
    let settings = DefaultSettings {
        verbose: false,
        presolve_enable: false,
        equilibrate_enable: false,
        iterative_refinement_enable: false,
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        ..Default::default()
    };
    let mut s = DefaultSolver::new(&p, &q, &a, &b, &[NonnegativeConeT(2 * n)], settings).unwrap();
    let mut times = vec![];
    for k in 0..2000 {
        let qq: Vec<f64> = q.iter().map(|v| v * (1.0 + 0.01 * (k % 7) as f64)).collect();
        let t = Instant::now();
        s.update_P(&val).unwrap();
        s.update_A(&aval).unwrap();
        s.update_q(&qq).unwrap();
        s.update_b(&b).unwrap();
        s.solve();
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(f64::total_cmp);
    println!("median {:.1} us, iters {}, status {:?}", times[1000], s.solution.iterations, s.solution.status);
}
