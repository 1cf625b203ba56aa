//! `aros-agent reestimate BAG`: the EKF run again on a record's raw inputs
//! (`/odom`, `/imu/data`, `/nmea_sentence` or `/fix`) with other noise
//! settings ([`crate::reestimate`]), and the metrics of the record as
//! recorded and as re-estimated, printed as `compare` prints them.
//!
//! The EKF starts from the bag's first pose, in the map frame of the bag's
//! `aros.orchard` origin (Simcoe's without one), with the defaults of
//! [`EkfParams`] changed by `--ekf`.

use super::metrics::{bag_metrics, MetricsError, Topics};
use crate::bag::Bag;
use crate::estimation::EkfParams;
use crate::metrics::TrialMetrics;
use crate::orchard::Path;
use crate::raw_input::ReplayError;
use crate::record::TickRecord;
use crate::sensors::gnss::LocalFrame;

/// Why a record could not be re-estimated.
#[derive(Debug, thiserror::Error)]
pub enum ReestimateError {
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    #[error("{0}")]
    Replay(#[from] ReplayError),
    #[error("`--ekf`: {0}")]
    Settings(String),
    #[error("`aros.orchard` metadata: `{0}` is not a latitude/longitude")]
    Origin(String),
}

/// The EKF's settings: the defaults with the fields of `json` (an object)
/// changed; an unknown field or a value that is not a positive finite
/// number is refused by name.
pub fn ekf_settings(json: Option<&str>) -> Result<EkfParams, ReestimateError> {
    let mut v = serde_json::to_value(EkfParams::default()).map_err(|e| ReestimateError::Settings(e.to_string()))?;
    if let Some(text) = json {
        let patch: serde_json::Value = serde_json::from_str(text).map_err(|e| ReestimateError::Settings(format!("not JSON: {e}")))?;
        let serde_json::Value::Object(patch) = patch else { return Err(ReestimateError::Settings("must be a JSON object".into())) };
        let fields = v.as_object_mut().expect("EkfParams is a struct");
        for (k, val) in patch {
            if !fields.contains_key(&k) {
                let known: Vec<&str> = fields.keys().map(String::as_str).collect();
                return Err(ReestimateError::Settings(format!("unknown field `{k}`; the fields are {}", known.join(", "))));
            }
            if !val.as_f64().is_some_and(|x| x.is_finite() && x > 0.0) {
                return Err(ReestimateError::Settings(format!("`{k}` must be a positive number, not {val}")));
            }
            fields.insert(k, val);
        }
    }
    serde_json::from_value(v).map_err(|e| ReestimateError::Settings(e.to_string()))
}

/// The bag's map frame: its `aros.orchard` origin, else Simcoe's.
fn frame_of(bag: &Bag) -> Result<LocalFrame, ReestimateError> {
    let Some(o) = bag.metadata.get("aros.orchard") else { return Ok(LocalFrame::simcoe()) };
    let num = |k: &str| o.get(k).and_then(|v| v.parse::<f64>().ok()).filter(|v| v.is_finite()).ok_or_else(|| ReestimateError::Origin(k.to_string()));
    Ok(LocalFrame::new(num("origin_lat")?, num("origin_lon")?))
}

/// The record as recorded and as re-estimated with `params`, and the
/// metrics of each.
pub fn reestimate_bag(bag: &Bag, path: &Path, topics: &Topics, params: EkfParams) -> Result<[(Vec<TickRecord>, TrialMetrics); 2], ReestimateError> {
    let (records, recorded) = bag_metrics(bag, path, topics)?;
    let t0 = bag.poses(&topics.pose).map_err(MetricsError::from)?.first().map(|p| p.0).ok_or_else(|| MetricsError::Empty(topics.pose.clone()))?;
    let inputs = bag.raw_inputs(t0).map_err(MetricsError::from)?;
    let start = records.first().map(|r| r.estimate).unwrap_or_default();
    let again = crate::reestimate::reestimate(&inputs, params, frame_of(bag)?, start, &records)?;
    let m = crate::metrics::compute(&again, crate::trial::MOTOR_DT);
    Ok([(records, recorded), (again, m)])
}
