//! Comparisons: the Table 2 and Table 3 metrics of any set of completed
//! trials, improvements over a baseline ((baseline / trial − 1) × 100, the
//! paper's), and the T-turn analysis.
//!
//! The baseline is the mean over the baseline trial's runs: every compared
//! trial of the same controller, variant and path. With one run per
//! controller that is the paper's comparison; with several seeds, the
//! improvement of one of the baseline's own runs is its seed noise around
//! zero, not against one arbitrary seed.

use crate::api::extract::Viewer;
use crate::api::trials;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::trials::lifecycle::TrialStatus;
use aros_agent::metrics::{improvement_pct, CrossTrack, Iac, Localization, MaxErrors, PaperRow, Rmse, SolverStats, TTurn, TrialMetrics};
use axum::extract::State;
use serde::{Deserialize, Serialize};

/// `POST /api/v1/comparisons`: which trials, and the baseline of the improvements.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"trial_ids": [1, 2], "baseline": 1}))]
pub struct CreateComparison {
    /// 1 to 50 completed trials.
    pub trial_ids: Vec<i64>,
    /// The trial whose controller the improvements are over (default: the
    /// first); with several runs of it, over their mean.
    #[serde(default)]
    pub baseline: Option<i64>,
}

/// The comparison: one row per trial, the baseline's first.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Comparison {
    pub baseline: i64,
    /// The runs whose mean the improvements are over: the baseline and every
    /// compared trial of its controller, variant and path.
    pub baseline_runs: Vec<i64>,
    pub trials: Vec<ComparisonRow>,
}

/// One trial's Tables 2 and 3, T-turns and improvements over the baseline.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ComparisonRow {
    pub trial_id: i64,
    pub controller: String,
    /// `paper` or `improved`.
    pub variant: String,
    pub kind: trials::TrialKind,
    pub robot_id: Option<i64>,
    pub path_id: i64,
    /// The run's seed, terrain and plant.
    pub config: crate::trials::settings::TrialSettings,
    pub rmse: Rmse,
    pub rmse_truth: Option<Rmse>,
    pub iac: Iac,
    pub tturn: TTurn,
    pub tturn_truth: Option<TTurn>,
    /// The paper's field results for this controller, to show beside ours.
    pub paper: Option<PaperRow>,
    pub localization: Option<Localization>,
    /// Against ground truth (simulations only).
    pub cross_track: Option<CrossTrack>,
    pub max_errors: Option<MaxErrors>,
    pub solver: SolverStats,
    pub duration_s: f64,
    pub improvement_pct: Improvement,
}

/// (baseline / trial − 1) × 100 per figure, the paper's improvement.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Improvement {
    pub rmse_sum: f64,
    pub iac_sum: f64,
    pub rmse: Rmse,
    pub rmse_truth: Option<Rmse>,
    pub iac: Iac,
}

fn rmse_imp(b: &Rmse, m: &Rmse) -> Rmse {
    let i = improvement_pct;
    Rmse { x: i(b.x, m.x), y: i(b.y, m.y), theta: i(b.theta, m.theta), v: i(b.v, m.v), omega: i(b.omega, m.omega), sum: i(b.sum, m.sum) }
}

#[utoipa::path(post, path = "/api/v1/comparisons", tag = "comparisons", request_body = CreateComparison, responses((status = 200, description = "Table 2 and 3 metrics, T-turns, improvements over the baseline", body = Comparison), (status = 404, description = "No such trial", body = crate::error::ErrorBody), (status = 409, description = "A trial has not completed", body = crate::error::ErrorBody), (status = 422, description = "No trials, or more than 50", body = crate::error::ErrorBody)))]
pub async fn create(_: Viewer, State(st): State<AppState>, ApiJson(req): ApiJson<CreateComparison>) -> ApiResult<ApiJson<Comparison>> {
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
        let m = match (t.status, t.metrics) {
            (TrialStatus::Completed, Some(m)) => m,
            _ => return Err(ApiError::Conflict(format!("trial {id} is {}, not completed: it has no metrics yet", t.status))),
        };
        loaded.push((t, m));
    }
    let (bc, bv, bp) =
        loaded.iter().find(|(t, _)| t.id == baseline).map(|(t, _)| (t.controller.clone(), t.variant.clone(), t.path_id)).expect("the baseline is loaded");
    let runs: Vec<_> = loaded.iter().filter(|(t, _)| t.controller == bc && t.variant == bv && t.path_id == bp).collect();
    let baseline_runs: Vec<i64> = runs.iter().map(|(t, _)| t.id).collect();
    let bm = TrialMetrics {
        rmse: Rmse::mean(&runs.iter().map(|(_, m)| m.rmse).collect::<Vec<_>>()),
        rmse_truth: runs.iter().map(|(_, m)| m.rmse_truth).collect::<Option<Vec<_>>>().map(|r| Rmse::mean(&r)),
        iac: Iac::mean(&runs.iter().map(|(_, m)| m.iac).collect::<Vec<_>>()),
        ..Default::default()
    };
    let rows = loaded
        .into_iter()
        .map(|(t, m)| ComparisonRow {
            trial_id: t.id,
            paper: aros_agent::metrics::paper_row(&t.controller),
            controller: t.controller,
            variant: t.variant,
            kind: t.kind,
            robot_id: t.robot_id,
            path_id: t.path_id,
            config: t.config,
            rmse: m.rmse,
            rmse_truth: m.rmse_truth,
            iac: m.iac,
            tturn: m.tturn,
            tturn_truth: m.tturn_truth,
            localization: m.localization,
            cross_track: m.cross_track_truth,
            max_errors: m.max_errors,
            solver: m.solver,
            duration_s: m.duration_s,
            improvement_pct: Improvement {
                rmse_sum: improvement_pct(bm.rmse.sum, m.rmse.sum),
                iac_sum: improvement_pct(bm.iac.sum, m.iac.sum),
                rmse: rmse_imp(&bm.rmse, &m.rmse),
                rmse_truth: bm.rmse_truth.zip(m.rmse_truth).map(|(b, m)| rmse_imp(&b, &m)),
                iac: Iac {
                    v: improvement_pct(bm.iac.v, m.iac.v),
                    omega: improvement_pct(bm.iac.omega, m.iac.omega),
                    sum: improvement_pct(bm.iac.sum, m.iac.sum),
                },
            },
        })
        .collect();
    Ok(ApiJson(Comparison { baseline, baseline_runs, trials: rows }))
}
