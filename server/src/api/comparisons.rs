//! Comparisons: the Table 2 and Table 3 metrics of any set of completed
//! trials, improvements over a baseline trial ((baseline / trial − 1) × 100,
//! the paper's), and the T-turn analysis.

use crate::api::trials;
use crate::auth::Viewer;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use aros_agent::metrics::improvement_pct;
use axum::extract::State;
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateComparison {
    pub trial_ids: Vec<i64>,
    #[serde(default)]
    pub baseline: Option<i64>,
}

fn num(v: &Value, p: &[&str]) -> f64 {
    p.iter().fold(v, |v, k| &v[*k]).as_f64().unwrap_or(f64::NAN)
}

#[utoipa::path(post, path = "/api/v1/comparisons", tag = "comparisons", request_body(content = serde_json::Value, description = "`{trial_ids: [...], baseline?}`"), responses((status = 200, description = "Table 2 and 3 metrics, T-turns, improvements over the baseline", body = serde_json::Value), (status = 409, description = "A trial has not completed", body = serde_json::Value)))]
pub async fn create(_: Viewer, State(st): State<AppState>, ApiJson(req): ApiJson<CreateComparison>) -> ApiResult<ApiJson<Value>> {
    let mut ids = req.trial_ids.clone();
    if ids.is_empty() || ids.len() > 50 {
        return Err(ApiError::Invalid(format!("`trial_ids`: 1 to 50 trials, got {}", ids.len())));
    }
    let baseline = req.baseline.unwrap_or(ids[0]);
    if !ids.contains(&baseline) {
        ids.insert(0, baseline);
    }
    let mut loaded = Vec::new();
    for id in &ids {
        let t = trials::load(&st, *id).await?;
        if t["status"] != "completed" || t["metrics"].is_null() {
            return Err(ApiError::Conflict(format!("trial {id} is {}, not completed: it has no metrics yet", t["status"].as_str().unwrap_or("?"))));
        }
        loaded.push(t);
    }
    let base = loaded.iter().find(|t| t["id"] == baseline).cloned().unwrap_or(Value::Null);
    let bm = &base["metrics"];
    let rows: Vec<Value> = loaded
        .iter()
        .map(|t| {
            let m = &t["metrics"];
            let imp = |group: &str, keys: &[&str]| -> Value {
                keys.iter().map(|k| (k.to_string(), json!(improvement_pct(num(bm, &[group, k]), num(m, &[group, k]))))).collect::<serde_json::Map<_, _>>().into()
            };
            let states = ["x", "y", "theta", "v", "omega", "sum"];
            json!({
                "trial_id": t["id"], "controller": t["controller"], "variant": t["params"]["variant"].as_str().unwrap_or("improved"), "kind": t["kind"], "robot_id": t["robot_id"], "path_id": t["path_id"], "config": t["config"],
                "rmse": m["rmse"], "rmse_truth": m["rmse_truth"], "iac": m["iac"],
                "tturn": m["tturn"], "tturn_truth": m["tturn_truth"],
                // The paper's field results for this controller, to show beside ours.
                "paper": aros_agent::metrics::paper_row(t["controller"].as_str().unwrap_or("")),
                "localization": m["localization"], "cross_track": m["cross_track_truth"], "max_errors": m["max_errors"], "solver": m["solver"], "duration_s": m["duration_s"],
                "improvement_pct": {
                    "rmse_sum": improvement_pct(num(bm, &["rmse", "sum"]), num(m, &["rmse", "sum"])),
                    "iac_sum": improvement_pct(num(bm, &["iac", "sum"]), num(m, &["iac", "sum"])),
                    "rmse": imp("rmse", &states), "rmse_truth": if m["rmse_truth"].is_null() || bm["rmse_truth"].is_null() { Value::Null } else { imp("rmse_truth", &states) }, "iac": imp("iac", &["v", "omega", "sum"]),
                },
            })
        })
        .collect();
    Ok(ApiJson(json!({"baseline": baseline, "trials": rows})))
}
