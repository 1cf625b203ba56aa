//! Behaviour that identifies the *right* CLF and SMC, not just a stable one.

use aros_agent::closed_loop::run_closed_loop;
use aros_agent::control::clf::{lyapunov, lyapunov_rate, ClfParams};
use aros_agent::control::{build, build_default, ControllerParams};
use aros_agent::geometry::Pose;
use aros_agent::model::rk4_step;
use aros_agent::reference::Trajectory;
use aros_agent::tracking::TrackingError;
use aros_agent::trajectories::{Circle, FigureEight, Line};

/// Along closed-loop trajectories of the CLF law, V of Eq. (15) never
/// increases, and its rate matches the V̇ derived from Eqs. (16)–(18). Control at 100 Hz so the
/// zero-order hold does not mask the continuous-time property.
#[test]
fn clf_lyapunov_function_decreases() {
    let p = ClfParams::default();
    for (name, traj) in [
        ("circle", Box::new(Circle { radius: 2.0, speed: 0.5 }) as Box<dyn Trajectory>),
        ("figure-eight", Box::new(FigureEight { size: 3.0, rate: 0.1 })),
        ("line", Box::new(Line { speed: 0.4, heading: 1.0 })),
    ] {
        for start in [Pose::new(0.0, 0.5, 0.3), Pose::new(-0.3, -0.4, -0.5), Pose::new(0.4, 0.2, 0.8)] {
            let mut c = build(&ControllerParams::Clf(p.clone())).unwrap();
            let dt = 0.01;
            let mut pose = start;
            let mut v_prev = f64::INFINITY;
            let v0 = lyapunov(&TrackingError::between(&pose, &traj.sample(0.0).pose()), p.k_y);
            for k in 0..2000 {
                let t = k as f64 * dt;
                let w = traj.window(t, 0, dt);
                let r = w.samples[0];
                let e = TrackingError::between(&pose, &r.pose());
                let v = lyapunov(&e, p.k_y);
                assert!(v <= v_prev + 1e-9, "{name}: V rose from {v_prev} to {v} at t={t}");
                let out = c.step(t, &pose, &w);
                if out.command == c.limits().enforce(out.command) && out.command.v.abs() < 0.999 && out.command.omega.abs() < 0.999 {
                    // Unsaturated: V̇ from Eq. (19) is non-positive and matches a finite difference.
                    let rate = lyapunov_rate(&e, &p);
                    assert!(rate <= 1e-12);
                    let next = rk4_step(&pose, &out.command, dt);
                    let e1 = TrackingError::between(&next, &traj.sample(t + dt).pose());
                    let fd = (lyapunov(&e1, p.k_y) - v) / dt;
                    assert!((fd - rate).abs() < 1e-3 + 0.02 * rate.abs(), "{name}: V̇ {fd} vs derived {rate}");
                }
                pose = rk4_step(&pose, &out.command, dt);
                v_prev = v;
            }
            assert!(v_prev < 0.01 * v0, "{name}: V should approach 0, got {v_prev} from {v0}");
        }
    }
}

/// The SMC's surfaces enter their boundary layer |s_i| ≤ Φ_i in finite time
/// and stay there.
#[test]
fn smc_surfaces_reach_the_boundary_layer() {
    let phi = [0.05, 0.05];
    for traj in [Box::new(Line { speed: 0.5, heading: 0.0 }) as Box<dyn Trajectory>, Box::new(Circle { radius: 2.0, speed: 0.5 })] {
        let mut c = build_default("smc").unwrap();
        let trace = run_closed_loop(c.as_mut(), traj.as_ref(), Pose::new(0.0, 0.5, 0.3), 0.2, 0, 30.0, 10);
        let s0 = trace[0].output.diagnostics.surfaces.unwrap();
        assert!(s0[1].abs() > phi[1], "the run must start outside the layer: s = {s0:?}");
        let entered = trace
            .iter()
            .position(|s| {
                let v = s.output.diagnostics.surfaces.unwrap();
                v[0].abs() <= phi[0] && v[1].abs() <= phi[1]
            })
            .expect("surfaces never reached the boundary layer");
        assert!(trace[entered].t < 10.0, "reached the layer only at t = {}", trace[entered].t);
        for s in &trace[entered..] {
            let v = s.output.diagnostics.surfaces.unwrap();
            assert!(v[0].abs() <= phi[0] && v[1].abs() <= phi[1], "left the layer at t = {}: {v:?}", s.t);
        }
    }
}
