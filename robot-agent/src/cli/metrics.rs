//! `aros-agent metrics BAG`: the paper's metrics (Table 2's RMSE, Table 3's
//! IAC, the T-turns, cross-track error, by segment) for any robot's ROS 2
//! bag, against a path, printed as `compare` prints them (its tables, or
//! its JSON with `--json`). The bag's pose and command topics make the
//! record ([`crate::bag_records`]); AROS's own exports also carry their
//! controller's solve times, the fix and the simulator's truth.

use crate::bag::{Bag, BagError};
use crate::bag_records::{records, BagSeries};
use crate::metrics::TrialMetrics;
use crate::orchard::Path;
use crate::record::TickRecord;

/// Where the record's parts are in the bag.
#[derive(Debug, Clone)]
pub struct Topics {
    /// Odometry, PoseStamped or PoseWithCovarianceStamped (map frame).
    pub pose: String,
    /// Twist or TwistStamped.
    pub cmd: String,
    /// The simulator's truth (Odometry), used when the bag has it.
    pub truth: String,
    /// AROS's tracking error (status, solve time, fix), used when present.
    pub tracking: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self { pose: "/aros/odometry".into(), cmd: "/cmd_vel".into(), truth: "/aros/ground_truth".into(), tracking: "/aros/tracking_error".into() }
    }
}

/// Why the metrics could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("{path}: {message}")]
    Path { path: String, message: String },
    #[error("topic `{0}` has no messages")]
    Empty(String),
}

/// A path file: AROS's own path JSON (`{"samples": [...], "segments":
/// [...]}`), the answer of `GET /api/v1/paths/{id}?full=true`
/// (`{"points": [{t, x, y, theta, v, omega, segment}]}`), or an upload's
/// `{"samples": [{t, x, y, theta, v, omega, segment?}]}` (straight where a
/// segment is not given). Times in seconds from the path's start, SI units.
pub fn load_path(file: &std::path::Path) -> Result<Path, MetricsError> {
    use crate::orchard::Segment;
    use crate::reference::ReferenceSample;
    let err = |message: String| MetricsError::Path { path: file.display().to_string(), message };
    let text = std::fs::read_to_string(file).map_err(|e| err(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| err(format!("not JSON: {e}")))?;
    let (key, items) = match (v.get("points"), v.get("samples")) {
        (Some(p), _) => ("points", p),
        (None, Some(s)) => ("samples", s),
        _ => return Err(err("expected an AROS path: `samples` (or `points`), each {t, x, y, theta, v, omega, segment}".into())),
    };
    let items = items.as_array().ok_or_else(|| err(format!("`{key}` must be an array")))?;
    let listed: Option<Vec<Segment>> = match v.get("segments") {
        Some(s) => Some(serde_json::from_value(s.clone()).map_err(|e| err(format!("`segments`: {e}")))?),
        None => None,
    };
    let mut samples = Vec::with_capacity(items.len());
    let mut segments = Vec::with_capacity(items.len());
    for (i, it) in items.iter().enumerate() {
        let num = |f: &str| {
            it.get(f).and_then(serde_json::Value::as_f64).filter(|x| x.is_finite()).ok_or_else(|| err(format!("`{key}[{i}].{f}`: a finite number is required")))
        };
        samples.push(ReferenceSample { t: num("t")?, x: num("x")?, y: num("y")?, theta: num("theta")?, v: num("v")?, omega: num("omega")? });
        let seg = match (&listed, it.get("segment")) {
            (Some(l), _) => *l.get(i).ok_or_else(|| err(format!("`segments` has {} entries for {} samples", l.len(), items.len())))?,
            (None, Some(s)) => serde_json::from_value(s.clone()).map_err(|e| err(format!("`{key}[{i}].segment`: {e}")))?,
            (None, None) => Segment::Straight,
        };
        segments.push(seg);
        if i > 0 && samples[i].t <= samples[i - 1].t {
            return Err(err(format!("`{key}[{i}].t`: times must increase")));
        }
    }
    if samples.len() < 2 {
        return Err(err("a path needs at least two samples".into()));
    }
    Ok(Path { samples, segments })
}

/// The bag's 25 Hz record against `path`, and its metrics.
pub fn bag_metrics(bag: &Bag, path: &Path, topics: &Topics) -> Result<(Vec<TickRecord>, TrialMetrics), MetricsError> {
    let poses = bag.poses(&topics.pose)?;
    if poses.is_empty() {
        return Err(MetricsError::Empty(topics.pose.clone()));
    }
    let commands = bag.twists(&topics.cmd)?;
    let truth = match bag.topics.contains_key(&topics.truth) {
        true => {
            let p = bag.poses(&topics.truth)?;
            let t = bag.twists(&topics.truth)?;
            Some(p.into_iter().zip(t).map(|((ns, pose), (_, tw))| (ns, pose, tw)).collect())
        }
        false => None,
    };
    let tracking = bag.tracking_errors(&topics.tracking)?;
    let r = records(&BagSeries { poses, commands, truth, tracking }, path);
    let m = crate::metrics::compute(&r, crate::trial::MOTOR_DT);
    Ok((r, m))
}
