//! Controllers declare their timing and the loop follows it: an MPC with
//! `dt: 0.1` runs every 0.1 s against a reference sampled 0.1 s apart, so
//! the tube planners are not re-initialised every step, and the tracking
//! stays within 20 % of Table 1's `dt: 0.2`. A period below one motor tick
//! is refused, naming `dt`.

use aros_agent::control::{ControllerKind, ControllerParams, ParamError};
use aros_agent::trial::{run_trial, TrialConfig, TrialResult};

fn params(kind: ControllerKind, overrides: serde_json::Value) -> ControllerParams {
    ControllerParams::from_json(kind, &overrides).unwrap()
}

fn run(p: ControllerParams) -> TrialResult {
    run_trial(&TrialConfig { controller: p, seed: 1, ..Default::default() }, &mut |_| {}).unwrap()
}

fn rmse_sum(r: &TrialResult) -> f64 {
    r.metrics.rmse.sum
}

#[test]
fn a_period_below_one_motor_tick_is_refused_naming_dt() {
    for kind in [ControllerKind::Nmpc, ControllerKind::Tbnmpc, ControllerKind::Mpsmc] {
        let e = ControllerParams::from_json(kind, &serde_json::json!({"dt": 0.02})).unwrap_err();
        assert!(matches!(&e, ParamError::Invalid { name, .. } if name == "dt"), "{kind:?}: {e}");
        assert!(e.to_string().contains("motor tick"), "{e}");
        assert!(ControllerParams::from_json(kind, &serde_json::json!({"dt": 1e-320})).is_err());
    }
    assert_eq!(params(ControllerKind::Nmpc, serde_json::json!({"dt": 0.1, "horizon": 20})).timing().window, 20);
}

#[test]
fn mpcs_at_dt_0_1_complete_the_default_trial_at_their_own_period() {
    let cases = [
        (ControllerKind::Nmpc, serde_json::json!({"dt": 0.1, "horizon": 20})),
        (ControllerKind::Tbnmpc, serde_json::json!({"dt": 0.1})),
        (ControllerKind::Mpsmc, serde_json::json!({"dt": 0.1})),
    ];
    let runs: Vec<(ControllerKind, TrialResult, TrialResult)> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|(kind, o)| {
                let (kind, o) = (*kind, o.clone());
                s.spawn(move || (kind, run(params(kind, o)), run(ControllerParams::default_for(kind))))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (kind, fast, base) in runs {
        assert!(fast.stop.is_none(), "{kind:?} at dt 0.1 stopped: {:?}", fast.stop);
        assert_eq!(fast.records.len(), base.records.len(), "{kind:?} completes the whole trial");
        let steps: Vec<f64> = fast.records.iter().filter(|r| r.control_step).map(|r| r.t).collect();
        assert!(steps.windows(2).all(|w| (w[1] - w[0] - 0.1).abs() < 0.041), "{kind:?} runs every 0.1 s (one motor tick of jitter)");
        let reinit = fast.records.iter().filter(|r| r.reinitialised).count();
        assert!(reinit * 20 < steps.len(), "{kind:?}: {reinit} of {} steps re-initialised the tube", steps.len());
        let (a, b) = (rmse_sum(&fast), rmse_sum(&base));
        assert!((a - b).abs() <= 0.2 * b, "{kind:?}: RMSE sum {a:.4} at dt 0.1 against {b:.4} at dt 0.2");
        eprintln!("{kind:?}: RMSE sum {a:.4} at dt 0.1, {b:.4} at dt 0.2; {reinit} re-initialisations in {} steps", steps.len());
    }
}
