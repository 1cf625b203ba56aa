//! The paper's metrics, computed from a trial's 25 Hz records.
//!
//! * RMSE of x, y, θ (wrapped), v and ω against the reference, and their
//!   sum (Table 2). States are the localization estimate (as the paper
//!   reports) or ground truth; inputs are the commands.
//! * IAC = ∫|v| dt and ∫|ω| dt of the commands, and their sum (Table 3).
//! * Improvement over a baseline: (baseline / controller − 1) × 100 %.
//! * T-turn analysis: the RMSE sum over small and over large T-turn
//!   sections, and how much worse large is, in %.
//! * Signed cross-track error, maximum errors, solver-time statistics.

use crate::geometry::wrap_angle;
use crate::orchard::Segment;
use crate::record::TickRecord;
use serde::{Deserialize, Serialize};

/// A number that may be NaN: serde_json writes NaN as null, so null reads back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Rmse {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
    pub sum: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Iac {
    pub v: f64,
    pub omega: f64,
    pub sum: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TTurn {
    /// RMSE sum over the small T-turn sections.
    pub small: f64,
    /// RMSE sum over the large T-turn sections.
    pub large: f64,
    /// (large / small − 1) × 100.
    pub change_pct: f64,
}

/// Table 2's RMSE (against the estimate) on the straight lanes and on the
/// T-turns apart, and each error's share of its squared sum accrued in the
/// turns: where a trial's error comes from.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SegmentRmse {
    pub straight: Rmse,
    pub turns: Rmse,
    /// Fraction of Σe² of (x, y, θ, v, ω) that accrued in the turns, 0–1.
    pub turn_share: [f64; 5],
    /// Fraction of the samples in the turns, 0–1.
    pub turn_time: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Localization {
    /// RMS of the estimate's position error against ground truth [m].
    pub position_rms_m: f64,
    /// The same, over samples in RTK fix; NaN (JSON null) with none.
    #[serde(deserialize_with = "nan_if_null")]
    #[cfg_attr(feature = "openapi", schema(nullable))]
    pub position_rms_rtk_m: f64,
    pub position_max_m: f64,
    pub heading_rms_rad: f64,
    /// Fraction of the trial in RTK fix.
    pub rtk_fraction: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CrossTrack {
    /// RMS of the signed cross-track error (left of the path positive) [m].
    pub rms_m: f64,
    pub max_abs_m: f64,
    /// Mean signed error: a bias to one side [m].
    pub mean_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SolverStats {
    /// Median solve time of the control steps [µs]; NaN (JSON null) without any.
    #[serde(deserialize_with = "nan_if_null")]
    #[cfg_attr(feature = "openapi", schema(nullable))]
    pub median_us: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[cfg_attr(feature = "openapi", schema(nullable))]
    pub p99_us: f64,
    pub max_us: f64,
    /// Control steps whose status was not nominal (fallback, safe stop, …).
    pub non_nominal_steps: usize,
    pub control_steps: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MaxErrors {
    pub position_m: f64,
    pub theta_rad: f64,
}

/// Everything a trial is judged by.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TrialMetrics {
    /// Table 2 against the EKF estimate (the paper's way).
    pub rmse: Rmse,
    /// Table 2 against ground truth. This and the other `Option`s below
    /// need the simulator's truth in every record: `null` (absent, not
    /// zero) for a real robot's trial.
    pub rmse_truth: Option<Rmse>,
    pub iac: Iac,
    pub tturn: TTurn,
    pub tturn_truth: Option<TTurn>,
    /// Table 2 on the lanes and on the turns apart (absent in metrics
    /// stored before it existed).
    #[serde(default)]
    pub by_segment: SegmentRmse,
    /// The estimate against ground truth.
    pub localization: Option<Localization>,
    pub cross_track: CrossTrack,
    pub cross_track_truth: Option<CrossTrack>,
    /// Largest errors against ground truth.
    pub max_errors: Option<MaxErrors>,
    pub solver: SolverStats,
    pub duration_s: f64,
}

/// The paper's Table 3 (field IAC over the 1538 s trial), in its column
/// order: (controller, ∫|v| dt [m], ∫|ω| dt [rad], sum).
pub const PAPER_TABLE3: [(&str, f64, f64, f64); 6] = [
    ("pd", 1212.1937, 221.2788, 1433.4725),
    ("clf", 1190.0362, 189.6777, 1379.7139),
    ("smc", 1188.0317, 187.9554, 1375.9871),
    ("mpsmc", 1181.8350, 177.1346, 1358.9696),
    ("nmpc", 1189.6999, 176.1430, 1365.8429),
    ("tbnmpc", 1183.1618, 176.9600, 1360.1218),
];

/// The paper's Table 2 (field RMSE against the EKF estimate over the
/// 1538 s trial): (controller, [x [m], y [m], θ [rad], v [m/s], ω [rad/s], sum]).
pub const PAPER_TABLE2: [(&str, [f64; 6]); 6] = [
    ("pd", [0.2484, 0.2045, 0.2144, 0.0505, 0.0499, 0.7678]),
    ("clf", [0.3181, 0.1669, 0.0669, 0.0288, 0.0263, 0.6070]),
    ("smc", [0.2447, 0.2140, 0.0636, 0.02755, 0.0337, 0.5836]),
    ("mpsmc", [0.1750, 0.1481, 0.0766, 0.0255, 0.0327, 0.4580]),
    ("nmpc", [0.1186, 0.1087, 0.01948, 0.0320, 0.0295, 0.3083]),
    ("tbnmpc", [0.1015, 0.0665, 0.0230, 0.0269, 0.0300, 0.2479]),
];

/// The paper's T-turn analysis (Sec. 5): how much worse, in %, the RMSE of
/// the large T-turn section is than the small one's, per controller.
pub const PAPER_TTURN_CHANGE_PCT: [(&str, f64); 6] = [("pd", 113.12), ("clf", 70.41), ("smc", 0.5), ("mpsmc", 81.13), ("nmpc", 17.62), ("tbnmpc", 4.76)];

/// One controller's row of the paper's results, for showing beside ours.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PaperRow {
    pub rmse: Rmse,
    pub iac: Iac,
    /// Large vs small T-turn RMSE, % worse.
    pub tturn_change_pct: f64,
}

/// The paper's results for a controller (by its API name), if it has one.
pub fn paper_row(controller: &str) -> Option<PaperRow> {
    let (_, r) = PAPER_TABLE2.iter().find(|r| r.0 == controller)?;
    let (_, v, omega, sum) = PAPER_TABLE3.iter().find(|r| r.0 == controller)?;
    let (_, tturn_change_pct) = PAPER_TTURN_CHANGE_PCT.iter().find(|r| r.0 == controller)?;
    Some(PaperRow {
        rmse: Rmse { x: r[0], y: r[1], theta: r[2], v: r[3], omega: r[4], sum: r[5] },
        iac: Iac { v: *v, omega: *omega, sum: *sum },
        tturn_change_pct: *tturn_change_pct,
    })
}

/// (baseline / value − 1) × 100, the paper's improvement.
pub fn improvement_pct(baseline: f64, value: f64) -> f64 {
    (baseline / value - 1.0) * 100.0
}

/// The mean of each field over `runs` (a controller's runs over several
/// seeds, the baseline of a comparison); all zero for none.
impl Rmse {
    pub fn mean(runs: &[Rmse]) -> Rmse {
        let n = runs.len().max(1) as f64;
        let f = |g: fn(&Rmse) -> f64| runs.iter().map(g).sum::<f64>() / n;
        Rmse { x: f(|r| r.x), y: f(|r| r.y), theta: f(|r| r.theta), v: f(|r| r.v), omega: f(|r| r.omega), sum: f(|r| r.sum) }
    }
}

impl Iac {
    /// The mean of each field over `runs`, as [`Rmse::mean`].
    pub fn mean(runs: &[Iac]) -> Iac {
        let n = runs.len().max(1) as f64;
        let f = |g: fn(&Iac) -> f64| runs.iter().map(g).sum::<f64>() / n;
        Iac { v: f(|r| r.v), omega: f(|r| r.omega), sum: f(|r| r.sum) }
    }
}

struct Acc {
    sq: [f64; 5],
    n: usize,
}

impl Acc {
    fn new() -> Self {
        Self { sq: [0.0; 5], n: 0 }
    }
    fn add(&mut self, e: [f64; 5]) {
        for (sq, e) in self.sq.iter_mut().zip(e) {
            *sq += e * e;
        }
        self.n += 1;
    }
    fn rmse(&self) -> Rmse {
        let r = self.sq.map(|s| if self.n > 0 { (s / self.n as f64).sqrt() } else { 0.0 });
        Rmse { x: r[0], y: r[1], theta: r[2], v: r[3], omega: r[4], sum: r.iter().sum() }
    }
}

/// Which pose of a record the errors are of: the estimate, or the truth
/// (only called when every record has it).
fn pose_of(r: &TickRecord, truth: bool) -> crate::geometry::Pose {
    if truth {
        r.truth.unwrap_or(r.estimate)
    } else {
        r.estimate
    }
}

fn errors(r: &TickRecord, truth: bool) -> [f64; 5] {
    let p = pose_of(r, truth);
    [p.x - r.reference.x, p.y - r.reference.y, wrap_angle(p.theta - r.reference.theta), r.command.v - r.reference.v, r.command.omega - r.reference.omega]
}

fn cross_track(r: &TickRecord, truth: bool) -> f64 {
    let p = pose_of(r, truth);
    let (s, c) = r.reference.theta.sin_cos();
    -s * (p.x - r.reference.x) + c * (p.y - r.reference.y)
}

fn tturn(records: &[TickRecord], truth: bool) -> TTurn {
    let (mut s, mut l) = (Acc::new(), Acc::new());
    for r in records {
        match r.segment {
            Segment::SmallTTurn => s.add(errors(r, truth)),
            Segment::LargeTTurn => l.add(errors(r, truth)),
            Segment::Straight => {}
        }
    }
    let (small, large) = (s.rmse().sum, l.rmse().sum);
    TTurn { small, large, change_pct: if small > 0.0 { improvement_pct(large, small) } else { 0.0 } }
}

fn by_segment(records: &[TickRecord]) -> SegmentRmse {
    let (mut straight, mut turns) = (Acc::new(), Acc::new());
    for r in records {
        match r.segment {
            Segment::Straight => straight.add(errors(r, false)),
            Segment::SmallTTurn | Segment::LargeTTurn => turns.add(errors(r, false)),
        }
    }
    let share = std::array::from_fn(|i| {
        let total = straight.sq[i] + turns.sq[i];
        if total > 0.0 {
            turns.sq[i] / total
        } else {
            0.0
        }
    });
    let n = (straight.n + turns.n).max(1) as f64;
    SegmentRmse { straight: straight.rmse(), turns: turns.rmse(), turn_share: share, turn_time: turns.n as f64 / n }
}

fn cross(records: &[TickRecord], truth: bool) -> CrossTrack {
    let e: Vec<f64> = records.iter().map(|r| cross_track(r, truth)).collect();
    let n = e.len().max(1) as f64;
    CrossTrack {
        rms_m: (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        max_abs_m: e.iter().map(|v| v.abs()).fold(0.0, f64::max),
        mean_m: e.iter().sum::<f64>() / n,
    }
}

/// Computes all metrics from 25 Hz records with their sample period `dt`.
pub fn compute(records: &[TickRecord], dt: f64) -> TrialMetrics {
    let has_truth = !records.is_empty() && records.iter().all(|r| r.truth.is_some());
    let (mut est, mut tru) = (Acc::new(), Acc::new());
    let mut iac = Iac::default();
    let (mut loc_sq, mut loc_rtk_sq, mut n_rtk, mut loc_max, mut head_sq) = (0.0, 0.0, 0usize, 0.0f64, 0.0);
    let mut max = MaxErrors::default();
    for r in records {
        est.add(errors(r, false));
        iac.v += r.command.v.abs() * dt;
        iac.omega += r.command.omega.abs() * dt;
        if let (true, Some(truth)) = (has_truth, r.truth) {
            let et = errors(r, true);
            tru.add(et);
            let d = r.estimate.distance_to(&truth);
            loc_sq += d * d;
            loc_max = loc_max.max(d);
            head_sq += wrap_angle(r.estimate.theta - truth.theta).powi(2);
            if r.fix == 4 {
                loc_rtk_sq += d * d;
                n_rtk += 1;
            }
            max.position_m = max.position_m.max(et[0].hypot(et[1]));
            max.theta_rad = max.theta_rad.max(et[2].abs());
        }
    }
    iac.sum = iac.v + iac.omega;
    let n = records.len().max(1) as f64;
    let control: Vec<&TickRecord> = records.iter().filter(|r| r.control_step).collect();
    let (median_us, p99_us) = median_p99(control.iter().map(|r| r.solve_us).collect());
    TrialMetrics {
        rmse: est.rmse(),
        rmse_truth: has_truth.then(|| tru.rmse()),
        iac,
        tturn: tturn(records, false),
        tturn_truth: has_truth.then(|| tturn(records, true)),
        by_segment: by_segment(records),
        localization: has_truth.then(|| Localization {
            position_rms_m: (loc_sq / n).sqrt(),
            position_rms_rtk_m: if n_rtk > 0 { (loc_rtk_sq / n_rtk as f64).sqrt() } else { f64::NAN },
            position_max_m: loc_max,
            heading_rms_rad: (head_sq / n).sqrt(),
            rtk_fraction: n_rtk as f64 / n,
        }),
        cross_track: cross(records, false),
        cross_track_truth: has_truth.then(|| cross(records, true)),
        max_errors: has_truth.then_some(max),
        solver: SolverStats {
            median_us,
            p99_us,
            max_us: control.iter().map(|r| r.solve_us).fold(0.0, f64::max),
            non_nominal_steps: control.iter().filter(|r| !r.status.is_nominal()).count(),
            control_steps: control.len(),
        },
        duration_s: records.last().map(|r| r.t).unwrap_or(0.0),
    }
}

/// Median and 99th percentile of a sample (nearest rank).
pub fn median_p99(mut xs: Vec<f64>) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    xs.sort_by(f64::total_cmp);
    let at = |q: f64| xs[((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len()) - 1];
    (at(0.5), at(0.99))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's improvement percentages follow from its own tables with
    /// (baseline / controller − 1) × 100.
    #[test]
    fn paper_improvements_are_reproduced_from_its_tables() {
        let rmse_sum = [("clf", 26.49), ("smc", 31.56), ("mpsmc", 67.64), ("nmpc", 149.04), ("tbnmpc", 209.72)];
        let pd = paper_row("pd").unwrap().rmse.sum;
        for (name, paper) in rmse_sum {
            let row = paper_row(name).unwrap();
            let parts = row.rmse.x + row.rmse.y + row.rmse.theta + row.rmse.v + row.rmse.omega;
            assert!((parts - row.rmse.sum).abs() < 6e-4, "{name}: the paper's sum is its columns' sum ({parts} vs {})", row.rmse.sum);
            let ours = improvement_pct(pd, row.rmse.sum);
            assert!((ours - paper).abs() < 0.006, "{name}: {ours:.3} vs paper {paper}");
        }
        let iac_pct = [("clf", 3.90), ("smc", 4.18), ("mpsmc", 5.48), ("nmpc", 4.95), ("tbnmpc", 5.39)];
        let sum_of = |c: &str| PAPER_TABLE3.iter().find(|r| r.0 == c).map(|r| r.3).unwrap();
        for (name, paper) in iac_pct {
            let v = sum_of(name);
            let ours = improvement_pct(sum_of("pd"), v);
            assert!((ours - paper).abs() < 0.006, "{name}: {ours:.3} vs paper {paper}");
        }
    }

    /// Lane and turn RMSE are computed over their own samples, and the
    /// shares add the squared errors: 3 lane samples with y error 0.1 and
    /// 1 turn sample with y error 0.2 give 0.04 / (0.03 + 0.04).
    #[test]
    fn errors_are_split_between_lanes_and_turns() {
        let rec = |segment, y_err: f64| TickRecord {
            t: 0.0,
            truth: None,
            truth_twist: None,
            estimate: crate::geometry::Pose::new(0.0, y_err, 0.0),
            reference: Default::default(),
            command: Default::default(),
            segment,
            fix: 4,
            control_step: false,
            status: crate::control::ControlStatus::Ok,
            solve_us: 0.0,
            iterations: 0,
            slip: None,
            reinitialised: false,
        };
        let records = [rec(Segment::Straight, 0.1), rec(Segment::Straight, -0.1), rec(Segment::Straight, 0.1), rec(Segment::LargeTTurn, 0.2)];
        let m = compute(&records, 0.04).by_segment;
        assert!((m.straight.y - 0.1).abs() < 1e-12 && (m.turns.y - 0.2).abs() < 1e-12, "{m:?}");
        assert!((m.turn_share[1] - 0.04 / 0.07).abs() < 1e-12, "{m:?}");
        assert_eq!((m.turn_share[0], m.turn_time), (0.0, 0.25));
    }
}
