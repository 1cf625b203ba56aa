//! NMPC solver settings compared in closed loop on the figure-eight: SQP mode,
//! QP form, Clarabel equilibration/refinement/tolerance. Env: DUR (s), ONLY
//! (row index), STEP (step tolerance).
use aros_agent::closed_loop::run_closed_loop;
use aros_agent::control::{build, nmpc::NmpcParams, ControllerParams};
use aros_agent::geometry::Pose;
use aros_agent::ocp::{QpForm, QpSettings, SqpMode};
use aros_agent::trajectories::FigureEight;
fn main() {
    let dur: f64 = std::env::var("DUR").ok().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let only: Option<usize> = std::env::var("ONLY").ok().and_then(|s| s.parse().ok());
    let cfgs = [
        (SqpMode::Converged, QpForm::Condensed, true, true, 1e-9),
        (SqpMode::Converged, QpForm::Condensed, false, false, 1e-8),
        (SqpMode::Converged, QpForm::Sparse, false, false, 1e-8),
        (SqpMode::RealTimeIteration, QpForm::Condensed, false, false, 1e-8),
        (SqpMode::RealTimeIteration, QpForm::Sparse, false, false, 1e-8),
    ];
    for (i, (mode, form, eq, ir, tol)) in cfgs.into_iter().enumerate() {
        if only.is_some_and(|o| o != i) {
            continue;
        }
        let mut p = NmpcParams::default();
        p.solver.mode = mode;
        p.solver.qp_form = form;
        if let Some(s) = std::env::var("STEP").ok().and_then(|s| s.parse().ok()) {
            p.solver.step_tolerance = s;
        }
        p.solver.qp = QpSettings { equilibrate: eq, iterative_refinement: ir, tol_gap: tol, tol_feas: tol, exact_tol: tol, ..Default::default() };
        let mut c = build(&ControllerParams::Nmpc(p)).unwrap();
        let tr = run_closed_loop(c.as_mut(), &FigureEight { size: 3.0, rate: 0.1 }, Pose::new(0.0, 0.5, 0.3), 0.2, 10, dur, 1);
        let mut t: Vec<f64> = tr.iter().map(|s| s.output.diagnostics.solve_time_us).collect();
        t.sort_by(f64::total_cmp);
        let it: f64 = tr.iter().map(|s| s.output.diagnostics.iterations as f64).sum::<f64>() / tr.len() as f64;
        let qit: f64 = tr.iter().map(|s| s.output.diagnostics.qp_iterations as f64).sum::<f64>() / tr.len() as f64;
        println!(
            "{mode:?} {form:?} eq={eq} ir={ir} tol={tol}: median {:.1} p99 {:.1} sqp it {it:.2} qp it {qit:.2} final err {:.5}",
            t[t.len() / 2],
            t[t.len() * 99 / 100],
            tr.last().unwrap().error.position_norm()
        );
    }
}
