//! Re-estimation: the EKF run again over a record's raw inputs
//! ([`crate::raw_input`]) with other settings, giving the estimate each
//! 25 Hz sample would have had. Pure: the inputs are replayed through
//! [`crate::raw_input::Replay`] at the loop's 1 ms step into the same
//! [`Localizer`] the onboard loop uses, so with the recorded settings and
//! start it gives back the recorded estimate.
//!
//! The robot's motion is the recorded one: the controller is not run
//! again, so the commands, the reference and the truth of each sample stay
//! as they were. The tracking metrics of a re-estimated record are that
//! motion as the new estimate sees it; its localization metrics (against
//! the simulator's truth, when there is one) are the new estimate's error.

use crate::estimation::EkfParams;
use crate::geometry::Pose;
use crate::localizer::Localizer;
use crate::raw_input::{RawInput, Replay, ReplayError};
use crate::record::TickRecord;
use crate::sensors::gnss::LocalFrame;

/// `records` with each estimate (and fix quality) replaced by what an EKF
/// with `params`, started at `start` in `frame`, makes of `inputs`.
pub fn reestimate(inputs: &[RawInput], params: EkfParams, frame: LocalFrame, start: Pose, records: &[TickRecord]) -> Result<Vec<TickRecord>, ReplayError> {
    let mut replay = Replay::new(inputs)?;
    let mut loc = Localizer::new(params, frame, start);
    let mut k = 0u64;
    let mut out = Vec::with_capacity(records.len());
    for r in records {
        let k_r = (r.t * 1000.0).round().max(0.0) as u64;
        while k <= k_r {
            let t = k as f64 * 1e-3;
            replay.advance_to(t);
            loc.step(&mut replay, t);
            k += 1;
        }
        out.push(TickRecord { estimate: loc.pose_at(r.t), fix: loc.fix(), ..*r });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orchard::Path;
    use crate::trial::{TrialConfig, TrialRunner};

    /// A simulated trial recorded with its raw inputs, 120 s of it.
    fn recorded() -> (TrialConfig, Vec<TickRecord>, Vec<RawInput>) {
        let cfg = TrialConfig::default();
        let path = std::sync::Arc::new(Path::orchard(&cfg.orchard, &cfg.path));
        let mut runner = TrialRunner::new(cfg.clone(), path).unwrap();
        runner.record_inputs();
        runner.advance_to(120.0);
        let inputs = runner.take_inputs().into_iter().flat_map(|(_, i)| i).collect();
        (cfg, runner.records().to_vec(), inputs)
    }

    fn rms_against_truth(records: &[TickRecord]) -> f64 {
        let sq: f64 = records.iter().map(|r| r.truth.map(|g| (r.estimate.x - g.x).powi(2) + (r.estimate.y - g.y).powi(2)).unwrap_or(0.0)).sum();
        (sq / records.len() as f64).sqrt()
    }

    /// With the recorded settings the replay is the loop's own estimate
    /// (the IMU's yaw goes through a quaternion and back: 1e-9 m).
    #[test]
    fn the_recorded_settings_give_back_the_recorded_estimate() {
        let (cfg, records, inputs) = recorded();
        let start = records[0].reference.pose();
        let again = reestimate(&inputs, cfg.ekf.clone(), cfg.orchard.frame(), start, &records).unwrap();
        let worst = records.iter().zip(&again).map(|(a, b)| (a.estimate.x - b.estimate.x).hypot(a.estimate.y - b.estimate.y)).fold(0.0, f64::max);
        assert!(worst < 1e-9, "worst {worst} m");
        assert!(records.iter().zip(&again).all(|(a, b)| a.fix == b.fix));
    }

    /// Telling the EKF the RTK fixes are 50 times noisier than they are
    /// (σ 0.35 m against 7 mm) makes it lean on the wheels: its error
    /// against the truth grows; the motion itself is unchanged.
    #[test]
    fn distrusting_the_rtk_fix_worsens_the_estimate_against_truth() {
        let (cfg, records, inputs) = recorded();
        let start = records[0].reference.pose();
        let loose = EkfParams { gnss_sigma_fixed: cfg.ekf.gnss_sigma_fixed * 50.0, ..cfg.ekf.clone() };
        let again = reestimate(&inputs, loose, cfg.orchard.frame(), start, &records).unwrap();
        let (before, after) = (rms_against_truth(&records), rms_against_truth(&again));
        assert!(after > 1.5 * before, "rms against truth {before} m recorded, {after} m re-estimated");
        assert!(records.iter().zip(&again).all(|(a, b)| a.command == b.command && a.truth == b.truth && a.reference == b.reference));
    }
}
