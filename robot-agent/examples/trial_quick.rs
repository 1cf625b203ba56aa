//! One trial per controller, printing the headline metrics.
use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::trial::{run_trial, TrialConfig};
fn main() {
    let which: Vec<String> = std::env::args().skip(1).collect();
    for kind in ControllerKind::ALL {
        if !which.is_empty() && !which.iter().any(|w| w == kind.name()) {
            continue;
        }
        let mut cfg = TrialConfig { controller: ControllerParams::default_for(kind), ..Default::default() };
        if let Ok(t) = std::env::var("TERRAIN") {
            cfg.terrain = t.parse().unwrap();
        }
        if let Ok(p) = std::env::var("PLANT") {
            cfg.plant = p.parse().unwrap();
        }
        if let Ok(d) = std::env::var("DURATION") {
            cfg.path.target_duration = d.parse().unwrap();
        }
        let t = std::time::Instant::now();
        let r = run_trial(&cfg, &mut |_| {}).unwrap();
        let m = r.metrics;
        if let Ok(f) = std::env::var("CSV") {
            let mut w = String::from("t,x,y,th,ex,ey,eth,rx,ry,rth,rv,rw,v,w,seg,fix,slip,tv,tw\n");
            for k in &r.records {
                w += &format!(
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:?},{},{},{},{}\n",
                    k.t,
                    k.truth.x,
                    k.truth.y,
                    k.truth.theta,
                    k.estimate.x,
                    k.estimate.y,
                    k.estimate.theta,
                    k.reference.x,
                    k.reference.y,
                    k.reference.theta,
                    k.reference.v,
                    k.reference.omega,
                    k.command.v,
                    k.command.omega,
                    k.segment,
                    k.fix,
                    k.slip,
                    k.truth_twist.v,
                    k.truth_twist.omega
                );
            }
            std::fs::write(format!("{f}_{kind}.csv"), w).unwrap();
        }
        println!("{kind}: {:.1}s wall | rmse x {:.4} y {:.4} th {:.4} v {:.4} w {:.4} sum {:.4} | iac v {:.1} w {:.1} | tturn {:.3}/{:.3} {:+.1}% | loc {:.3} rtk {:.3} ({:.0}% rtk) | xt max {:.3} | solver med {:.0}us non-nominal {}",
            t.elapsed().as_secs_f64(), m.rmse.x, m.rmse.y, m.rmse.theta, m.rmse.v, m.rmse.omega, m.rmse.sum, m.iac.v, m.iac.omega, m.tturn.small, m.tturn.large, m.tturn.change_pct,
            m.localization.position_rms_m, m.localization.position_rms_rtk_m, 100.0 * m.localization.rtk_fraction, m.cross_track_truth.max_abs_m, m.solver.median_us, m.solver.non_nominal_steps);
    }
}
