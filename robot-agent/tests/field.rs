//! The field simulator: plant physics, the EKF's consistency, determinism,
//! and the trial runner end to end.

use aros_agent::cli::compare::{configs_for, run_parallel};
use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::estimation::{Ekf, EkfParams};
use aros_agent::geometry::{Pose, Twist};
use aros_agent::metrics::PAPER_TABLE3;
use aros_agent::model::rk4_step;
use aros_agent::orchard::{Orchard, Path, PathSpec};
use aros_agent::sim::{DynamicPlant, Plant, PlatformParams, Terrain, TerrainKind};
use aros_agent::trial::{run_trial, TrialConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn drive(kind: TerrainKind, cmd: Twist, secs: f64) -> DynamicPlant {
    let mut p = DynamicPlant::new(PlatformParams::default(), Pose::default());
    let t = Terrain::flat(kind);
    p.set_command(cmd);
    for _ in 0..(secs * 1000.0) as usize {
        p.step(0.001, &t);
    }
    p
}

/// Ground speed over rim speed, and the ICR expansion χ = (V_R − V_L)/(ω B).
fn a_and_chi(p: &DynamicPlant) -> (f64, f64) {
    let s = p.state();
    let rim = 0.5 * (s.rim[0] + s.rim[1]);
    (s.u / rim, (s.rim[1] - s.rim[0]) / (s.omega * p.p.track))
}

#[test]
fn slip_appears_on_soft_ground_and_nearly_vanishes_on_firm() {
    let firm = drive(TerrainKind::Firm, Twist::new(0.8, 0.0), 8.0);
    let soft = drive(TerrainKind::Soft, Twist::new(0.8, 0.0), 8.0);
    let melt = drive(TerrainKind::Snowmelt, Twist::new(0.8, 0.0), 8.0);
    assert!(firm.state().slip < 0.005, "firm slip {}", firm.state().slip);
    assert!(soft.state().slip > 3.0 * firm.state().slip, "soft {} vs firm {}", soft.state().slip, firm.state().slip);
    assert!(melt.state().slip > soft.state().slip);
    // The ground speed falls short of the rim speed by the slip.
    assert!(a_and_chi(&firm).0 > 0.995 && a_and_chi(&soft).0 < 0.995);
    // In a turn the ICR expands beyond the track (χ > 1), more on soft ground.
    let (_, chi_firm) = a_and_chi(&drive(TerrainKind::Firm, Twist::new(0.4, 0.4), 8.0));
    let (_, chi_soft) = a_and_chi(&drive(TerrainKind::Soft, Twist::new(0.4, 0.4), 8.0));
    assert!(chi_firm > 1.0 && chi_soft > chi_firm, "χ firm {chi_firm}, soft {chi_soft}");
}

#[test]
fn plant_kinematic_sanity() {
    // At rest it stays at rest; straight ahead it does not drift sideways.
    let rest = drive(TerrainKind::Soft, Twist::ZERO, 3.0);
    assert!(rest.state().pose.distance_to(&Pose::default()) < 1e-9);
    let straight = drive(TerrainKind::Soft, Twist::new(0.6, 0.0), 5.0);
    assert!(straight.state().pose.y.abs() < 1e-9 && straight.state().pose.theta.abs() < 1e-9);
    assert!(straight.state().pose.x > 2.0);
    // A left turn is the mirror image of a right turn.
    let l = drive(TerrainKind::Soft, Twist::new(0.4, 0.3), 5.0);
    let r = drive(TerrainKind::Soft, Twist::new(0.4, -0.3), 5.0);
    assert!((l.state().omega + r.state().omega).abs() < 1e-9 && (l.state().pose.y + r.state().pose.y).abs() < 1e-9);
    // Motor lag: the rims do not reach a step command instantly.
    let early = drive(TerrainKind::Firm, Twist::new(1.0, 0.0), 0.1);
    assert!(early.state().rim[0] < 0.5);
}

#[test]
fn plant_energy_balance() {
    for kind in [TerrainKind::Firm, TerrainKind::Soft] {
        let mut p = DynamicPlant::new(PlatformParams::default(), Pose::default());
        let t = Terrain::flat(kind);
        for (k, cmd) in [Twist::new(0.8, 0.0), Twist::new(0.4, 0.5), Twist::new(0.0, -0.6), Twist::ZERO].into_iter().enumerate() {
            p.set_command(cmd);
            for _ in 0..3000 {
                p.step(0.001, &t);
            }
            let s = p.state();
            let ke = 0.5 * p.p.mass * (s.u * s.u + s.w * s.w) + 0.5 * p.p.yaw_inertia * s.omega * s.omega;
            assert!(s.dissipated >= 0.0, "{kind:?}: negative dissipation");
            // Work in = kinetic energy + dissipation, on flat ground.
            let err = (s.drive_work - s.dissipated - ke).abs();
            assert!(err <= 0.02 * s.drive_work.abs().max(1.0), "{kind:?} phase {k}: work {} vs KE {ke} + dissipated {}", s.drive_work, s.dissipated);
        }
    }
}

/// NEES of the pose over Monte Carlo runs with sensors whose noise matches
/// the filter's model: the average must lie within its 95 % χ² bounds.
#[test]
fn ekf_is_consistent_nees_within_chi_square_bounds() {
    // The truth here is the unicycle itself: no slip, no skid.
    let p = EkfParams { q_xy: 1e-8, q_theta: 1e-8, q_v: 1e-4, q_w: 1e-4, slip_sigma: 0.0, icr_sigma: 0.0, gnss_sigma_fixed: 0.015, ..Default::default() };
    let runs = 30;
    let steps = 14 * 40;
    let mut nees_sum = 0.0;
    let (mut pos_nees, mut th_nees) = (0.0, 0.0);
    let mut count = 0usize;
    for run in 0..runs {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + run);
        let n = Normal::new(0.0, 1.0).unwrap();
        let u = Twist::new(0.5, 0.2);
        let mut truth = Pose::default();
        let mut f = Ekf::new(p.clone(), truth);
        let bias = 0.003;
        for k in 1..=steps {
            truth = rk4_step(&truth, &u, 1.0 / 14.0);
            f.predict(1.0 / 14.0);
            let (sv, sw) = (0.03 + 0.1 * u.v, 0.05 + 0.5 * u.omega);
            f.update_wheels(Twist::new(u.v + sv * n.sample(&mut rng), u.omega + sw * n.sample(&mut rng)));
            f.update_gyro(u.omega + bias + p.gyro_sigma * n.sample(&mut rng));
            f.update_yaw(aros_agent::geometry::wrap_angle(truth.theta + p.yaw_sigma * n.sample(&mut rng)));
            if k % 3 == 0 {
                f.update_gnss(truth.x + 0.015 * n.sample(&mut rng), truth.y + 0.015 * n.sample(&mut rng), 4);
            }
            if k > 14 * 10 {
                let e = nalgebra::Vector3::new(f.pose().x - truth.x, f.pose().y - truth.y, aros_agent::geometry::wrap_angle(f.pose().theta - truth.theta));
                let pinv = f.pose_covariance().try_inverse().unwrap();
                nees_sum += (e.transpose() * pinv * e)[(0, 0)];
                let cov = f.pose_covariance();
                pos_nees += e.x * e.x / cov[(0, 0)] + e.y * e.y / cov[(1, 1)];
                th_nees += e.z * e.z / cov[(2, 2)];
                count += 1;
            }
        }
    }
    // Samples are correlated in time, so bound with the number of runs (the
    // independent draws): mean NEES · runs ~ χ²(3 · runs). 95 % bounds for
    // 90 DoF: [65.6, 118.1].
    let mean = nees_sum / count as f64;
    eprintln!("NEES {mean:.3}: x+y {:.3}, θ {:.3}", pos_nees / count as f64, th_nees / count as f64);
    let (lo, hi) = (65.6 / runs as f64, 118.1 / runs as f64);
    assert!(mean > lo && mean < hi, "mean NEES {mean:.3} outside [{lo:.3}, {hi:.3}] (3 DoF)");
}

fn short_trial(kind: ControllerKind, seed: u64) -> aros_agent::trial::TrialResult {
    let mut cfg = TrialConfig { controller: ControllerParams::default_for(kind), seed, ..Default::default() };
    cfg.path.target_duration = 200.0;
    run_trial(&cfg, &mut |_| {}).unwrap()
}

#[test]
fn trials_are_deterministic_per_seed() {
    let a = short_trial(ControllerKind::Clf, 7);
    let b = short_trial(ControllerKind::Clf, 7);
    let c = short_trial(ControllerKind::Clf, 8);
    assert_eq!(a.records, b.records);
    assert_ne!(a.records, c.records);
}

/// The acceptance run: all six controllers on the default trial
/// (the paper's scale, soft ground, force-based plant, seed 1).
#[test]
fn default_trial_every_controller_tracks_the_path_localizes_within_5_cm_and_matches_table_3() {
    let path = Path::orchard(&Orchard::simcoe(), &PathSpec::default());
    let template = TrialConfig::default();
    let configs = configs_for(&template, &ControllerKind::ALL, &[1], None, aros_agent::control::params::Variant::Improved);
    let results = run_parallel(configs, &path, false).unwrap();
    for r in &results {
        let (c, m) = (r.controller.as_str(), &r.metrics);
        assert!((m.duration_s - 1543.0).abs() < 15.0, "{c}: duration {}", m.duration_s);
        let loc = m.localization.expect("a simulated trial has ground truth");
        assert!(loc.position_rms_rtk_m <= 0.05, "{c}: EKF RMS in RTK fix {:.4} m", loc.position_rms_rtk_m);
        assert!(loc.rtk_fraction > 0.5, "{c}");
        // It tracks the whole path: no safety stop (commands flow to the end),
        // a bounded error, and it ends at the start.
        let max = m.max_errors.expect("a simulated trial has ground truth");
        assert!(max.position_m < 3.5, "{c}: max error {}", max.position_m);
        let last = r.records.last().unwrap();
        assert!(last.truth.unwrap().distance_to(&r.records[0].truth.unwrap()) < 0.3, "{c} ends {last:?}");
        let moving = r.records.iter().filter(|k| k.t < path.duration() - 5.0 && k.reference.v > 0.5);
        assert!(moving.clone().all(|k| k.command.v > 0.0), "{c}: a safety stop zeroed the commands");
        assert!(r.records.iter().all(|k| k.command.v.abs() <= 1.0 && k.command.omega.abs() <= 1.0), "{c}: limits");
        let expected = (m.duration_s / 0.2) as usize;
        assert!(m.solver.control_steps.abs_diff(expected) <= 2, "{c}: {} control steps for {} s", m.solver.control_steps, m.duration_s);
        // Table 3 within ±25 %.
        let (_, v, w, _) = PAPER_TABLE3.iter().find(|p| p.0 == c).copied().unwrap();
        eprintln!(
            "{c}: IAC v {:.1} (paper {v}), ω {:.1} (paper {w}), EKF RTK {:.3} m",
            m.iac.v,
            m.iac.omega,
            m.localization.map_or(f64::NAN, |l| l.position_rms_rtk_m)
        );
        assert!((m.iac.v / v - 1.0).abs() <= 0.25, "{c}: IAC v {:.1} vs the paper's {v}", m.iac.v);
        assert!((m.iac.omega / w - 1.0).abs() <= 0.25, "{c}: IAC ω {:.1} vs the paper's {w}", m.iac.omega);
    }
    assert_eq!(results[0].records.len(), results[1].records.len());
}

/// The calibrated twin (`docs/twin/calibration.json`, fitted on the NMPC
/// row only by `scripts/calibrate_twin.py`) with the paper-faithful
/// controllers: every controller still drives the whole path and its IAC
/// stays within ±25 % of Table 3.
#[test]
fn calibrated_world_paper_variants_keep_the_table_3_band() {
    let cal: serde_json::Value = serde_json::from_str(include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/twin/calibration.json"))).unwrap();
    let disturbance: aros_agent::sim::disturbance::Disturbance = serde_json::from_value(cal["fitted"].clone()).unwrap();
    disturbance.validate().unwrap();
    let path = Path::orchard(&Orchard::simcoe(), &PathSpec::default());
    let template = TrialConfig { disturbance, ..TrialConfig::default() };
    let configs = configs_for(&template, &ControllerKind::ALL, &[1], None, aros_agent::control::params::Variant::Paper);
    let results = run_parallel(configs, &path, false).unwrap();
    for r in &results {
        let (c, m) = (r.controller.as_str(), &r.metrics);
        assert!((m.duration_s - 1543.0).abs() < 15.0, "{c}: duration {}", m.duration_s);
        let moving = r.records.iter().filter(|k| k.t < path.duration() - 5.0 && k.reference.v > 0.5);
        assert!(moving.clone().all(|k| k.command.v > 0.0), "{c}: a safety stop zeroed the commands");
        let (_, v, w, _) = PAPER_TABLE3.iter().find(|p| p.0 == c).copied().unwrap();
        eprintln!("calibrated, paper {c}: IAC v {:.1} (paper {v}), ω {:.1} (paper {w})", m.iac.v, m.iac.omega);
        assert!((m.iac.v / v - 1.0).abs() <= 0.25, "{c}: IAC v {:.1} vs the paper's {v}", m.iac.v);
        assert!((m.iac.omega / w - 1.0).abs() <= 0.25, "{c}: IAC ω {:.1} vs the paper's {w}", m.iac.omega);
    }
}

mod safety {
    use super::{Orchard, Path, PathSpec};
    use aros_agent::control::{ControllerKind, ControllerParams};
    use aros_agent::trial::{SafetyStop, TrialConfig, TrialRunner};
    use std::sync::Arc;

    fn runner(cfg: TrialConfig) -> TrialRunner {
        let path = Arc::new(Path::orchard(&Orchard::simcoe(), &PathSpec { target_duration: 200.0, ..Default::default() }));
        TrialRunner::new(cfg, path).unwrap()
    }

    fn cfg() -> TrialConfig {
        TrialConfig { controller: ControllerParams::default_for(ControllerKind::Pd), ..Default::default() }
    }

    #[test]
    fn estop_zeroes_the_motors_within_one_motor_period() {
        let mut r = runner(cfg());
        r.advance_to(20.0);
        assert!(r.records().last().unwrap().command.v > 0.3);
        let n = r.records().len();
        r.estop();
        r.advance_to(20.04);
        assert_eq!(r.safety_stop(), Some(SafetyStop::Estop));
        let after = &r.records()[n..];
        assert!(!after.is_empty() && after.iter().all(|k| k.command == aros_agent::geometry::Twist::ZERO), "{after:?}");
    }

    #[test]
    fn watchdog_zeroes_the_motors_when_the_controller_stalls_and_recovers() {
        let mut r = runner(cfg());
        r.advance_to(20.0);
        // The last command came at t = 19.8 s (the 5 Hz tick before 20 s).
        r.stall_controller(true);
        r.advance_to(20.25);
        assert!(r.records().last().unwrap().command.v > 0.0, "within 0.5 s the held command stands");
        r.advance_to(20.8);
        assert_eq!(r.safety_stop(), Some(SafetyStop::Watchdog));
        assert_eq!(r.records().last().unwrap().command, aros_agent::geometry::Twist::ZERO);
        r.stall_controller(false);
        r.advance_to(21.5);
        assert_eq!(r.safety_stop(), None, "commands flow again");
        assert!(r.records().last().unwrap().command.v > 0.0);
    }

    #[test]
    fn geofence_stops_a_robot_that_leaves_the_orchard() {
        let mut c = cfg();
        c.safety.geofence_margin_m = -20.0; // a fence smaller than the path itself
        let mut r = runner(c);
        r.advance_to(60.0);
        assert_eq!(r.safety_stop(), Some(SafetyStop::Geofence));
        assert_eq!(r.records().last().unwrap().command, aros_agent::geometry::Twist::ZERO);
    }

    #[test]
    fn gnss_loss_longer_than_allowed_stops_the_robot() {
        let mut c = cfg();
        c.safety.gnss_loss_s = 0.1; // shorter than the 0.2 s GNSS period
        let mut r = runner(c);
        r.advance_to(2.0);
        assert_eq!(r.safety_stop(), Some(SafetyStop::GnssLoss));
    }
}
