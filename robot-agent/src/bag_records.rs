//! A bag's poses and commands as the 25 Hz record the paper's metrics are
//! computed on ([`crate::metrics::compute`]), against a path: pure.
//!
//! The record's clock starts at the first pose (the path's t = 0) and ticks
//! every 40 ms ([`crate::trial::MOTOR_DT`]) to the last pose. At each tick
//! the latest pose and command logged no later than half a tick after it
//! are taken (a zero command before the first), and the reference is the
//! path's sample at the tick's time, its segment the path's (straight past
//! the path's end, as in a trial). A bag AROS exported has a pose and a
//! command at every tick, so its record is the trial's own; with AROS's
//! `/aros/tracking_error` the controller's status, solve time and the fix
//! come back too, and with a ground truth the truth-based metrics.

use crate::geometry::{Pose, Twist};
use crate::orchard::{Path, Segment};
use crate::record::TickRecord;
use crate::reference::Trajectory;
use crate::ros2_msgs::TrackingError;

/// What a record is built from; times are log times [ns].
#[derive(Debug, Clone, Default)]
pub struct BagSeries {
    pub poses: Vec<(u64, Pose)>,
    pub commands: Vec<(u64, Twist)>,
    pub truth: Option<Vec<(u64, Pose, Twist)>>,
    pub tracking: Option<Vec<(u64, TrackingError)>>,
}

/// The index of the latest element of `xs` (sorted by time) logged at or
/// before `ns`, moving `at` forward.
fn latest<T>(xs: &[(u64, T)], at: &mut usize, ns: u64) -> Option<usize> {
    while *at + 1 < xs.len() && xs[*at + 1].0 <= ns {
        *at += 1;
    }
    (!xs.is_empty() && xs[*at].0 <= ns).then_some(*at)
}

/// The 25 Hz record of `s` against `path`; empty without poses.
pub fn records(s: &BagSeries, path: &Path) -> Vec<TickRecord> {
    let Some(&(t0, _)) = s.poses.first() else { return Vec::new() };
    let last = s.poses.last().map(|p| p.0).unwrap_or(t0);
    let tick_ns = (crate::trial::MOTOR_DT * 1e9).round() as u64;
    let (mut ip, mut ic, mut it, mut ie) = (0usize, 0usize, 0usize, 0usize);
    let truth: Vec<(u64, (Pose, Twist))> = s.truth.as_ref().map(|v| v.iter().map(|(ns, p, t)| (*ns, (*p, *t))).collect()).unwrap_or_default();
    let mut out = Vec::new();
    let mut k = 0u64;
    loop {
        let tick = t0 + k * tick_ns;
        if tick > last + tick_ns / 2 {
            break;
        }
        let at = tick + tick_ns / 2;
        let t = k as f64 * crate::trial::MOTOR_DT;
        let pose = s.poses[latest(&s.poses, &mut ip, at).unwrap_or(0)].1;
        let command = latest(&s.commands, &mut ic, at).map(|i| s.commands[i].1).unwrap_or(Twist::ZERO);
        let truth_now = latest(&truth, &mut it, at).map(|i| truth[i].1);
        let te = s.tracking.as_ref().and_then(|v| latest(v, &mut ie, at).map(|i| &v[i].1));
        out.push(TickRecord {
            t,
            truth: truth_now.map(|p| p.0),
            truth_twist: truth_now.map(|p| p.1),
            estimate: pose,
            reference: path.sample(t),
            command,
            segment: if t <= path.duration() { path.segment_at(t) } else { Segment::Straight },
            fix: te.map(|e| e.fix).unwrap_or(4),
            control_step: te.is_some_and(|e| e.control_step),
            status: te.and_then(|e| serde_json::from_value(serde_json::Value::String(e.status.clone())).ok()).unwrap_or(crate::control::ControlStatus::Ok),
            solve_us: te.map(|e| e.solve_us).unwrap_or(0.0),
            iterations: te.map(|e| e.iterations).unwrap_or(0),
            slip: None,
            reinitialised: false,
        });
        k += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orchard::{Orchard, PathSpec};

    #[test]
    fn poses_at_other_rates_are_held_to_the_tick_and_commands_start_at_zero() {
        let path = Path::orchard(&Orchard::simcoe(), &PathSpec::default());
        let t0 = 1_700_000_000_000_000_000u64;
        // Poses at 10 Hz for 1 s, a command from 0.35 s on.
        let poses: Vec<(u64, Pose)> = (0..=10).map(|i| (t0 + i * 100_000_000, Pose::new(i as f64 * 0.1, 0.0, 0.0))).collect();
        let commands = vec![(t0 + 350_000_000, Twist::new(0.5, 0.1))];
        let r = records(&BagSeries { poses, commands, ..Default::default() }, &path);
        assert_eq!(r.len(), 26, "0 to 1 s at 25 Hz");
        assert_eq!(r[1].estimate.x, 0.0, "at 40 ms the 0 ms pose is the latest");
        assert_eq!(r[3].estimate.x, 0.1, "at 120 ms, the 100 ms pose");
        assert_eq!(r[8].command, Twist::ZERO, "320 ms: no command yet");
        assert_eq!(r[9].command, Twist::new(0.5, 0.1), "360 ms");
        assert!((r[25].t - 1.0).abs() < 1e-12);
        assert_eq!(r[10].reference, path.sample(0.4));
    }
}
