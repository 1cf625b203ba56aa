//! `POST /api/v1/simulations`: controllers on a path against the mock
//! motors, validated here and run by [`crate::simulation`]; a full queue
//! answers 503 with `Retry-After`.

use crate::api::extract::Operator;
use crate::audit::{self, Action, Target};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::simulation::start_batch;
use crate::state::AppState;
use crate::trials::lifecycle::TrialStatus;
use crate::trials::settings::TrialSettings;
use aros_agent::control::{ControllerKind, ControllerParams};
use axum::extract::State;
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::json;
use std::sync::Arc;

/// A controller to simulate: its name (Table 1's parameters), or its name
/// with overrides.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ControllerSpec {
    /// `pd`, `clf`, `smc`, `nmpc`, `tbnmpc` or `mpsmc`.
    Name(String),
    WithParams {
        controller: String,
        /// Overrides of Table 1; absent or null for Table 1.
        #[serde(default)]
        params: Option<aros_agent::control::ParamOverrides>,
    },
}

/// `POST /api/v1/simulations`: controllers to run on a path, server-side.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateSimulation {
    pub path_id: i64,
    pub controllers: Vec<ControllerSpec>,
    #[serde(default)]
    pub seed: Option<u64>,
    /// Several seeds (1–10, distinct): every controller runs once per seed,
    /// for mean ± σ over seeds. Not with `seed`.
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    #[serde(default)]
    pub terrain: Option<String>,
    #[serde(default)]
    pub plant: Option<String>,
}

/// Most seeds in one batch.
pub const MAX_SEEDS: usize = 10;

/// The seeds a request asks for: `seeds`, else `[seed]` (default 1).
fn seeds_of(req: &CreateSimulation) -> Result<Vec<u64>, ApiError> {
    let Some(seeds) = &req.seeds else { return Ok(vec![req.seed.unwrap_or(1)]) };
    if req.seed.is_some() {
        return Err(ApiError::Invalid("`seeds`: give `seed` or `seeds`, not both".into()));
    }
    if seeds.is_empty() || seeds.len() > MAX_SEEDS {
        return Err(ApiError::Invalid(format!("`seeds`: 1 to {MAX_SEEDS} seeds, got {}", seeds.len())));
    }
    if let Some((i, s)) = seeds.iter().enumerate().find(|(i, s)| seeds[..*i].contains(s)) {
        return Err(ApiError::Invalid(format!("`seeds[{i}]`: seed {s} is given twice")));
    }
    Ok(seeds.clone())
}

#[utoipa::path(post, path = "/api/v1/simulations", tag = "simulations", request_body = CreateSimulation, responses((status = 202, description = "Trial ids; results are stored as trials", body = SimulationsQueued), (status = 404, description = "No such path", body = crate::error::ErrorBody), (status = 422, description = "Unknown controller or invalid parameter", body = crate::error::ErrorBody), (status = 503, description = "The queue is full: retry after `Retry-After` seconds", body = crate::error::ErrorBody)))]
pub async fn create(
    Operator(a): Operator,
    State(st): State<AppState>,
    ApiJson(req): ApiJson<CreateSimulation>,
) -> ApiResult<(StatusCode, ApiJson<SimulationsQueued>)> {
    if req.controllers.is_empty() || req.controllers.len() > 12 {
        return Err(ApiError::Invalid(format!("`controllers`: 1 to 12 entries, got {}", req.controllers.len())));
    }
    let (_, terrain, plant) = TrialSettings::resolve(req.seed, req.terrain.as_deref(), req.plant.as_deref())?;
    let seeds = seeds_of(&req)?;
    let mut params = Vec::new();
    for (i, c) in req.controllers.iter().enumerate() {
        let (name, overrides) = match c {
            ControllerSpec::Name(n) => (n.as_str(), None),
            ControllerSpec::WithParams { controller, params } => (controller.as_str(), params.as_ref()),
        };
        let kind: ControllerKind = name.parse().map_err(|e: aros_agent::control::ParamError| ApiError::Invalid(format!("`controllers[{i}]`: {e}")))?;
        params.push(ControllerParams::resolve(kind, overrides).map_err(|e| ApiError::Invalid(format!("`controllers[{i}].params`: {e}")))?);
    }
    let (_, orchard_id, _, path) = crate::api::paths::load(&st, req.path_id).await?;
    // The world is the path's orchard (its trees, terrain extent and map
    // frame); a path uploaded without one drives in the demo orchard.
    let orchard = match orchard_id {
        Some(id) => crate::api::orchards::load(&st, id).await?,
        None => aros_agent::orchard::Orchard::simcoe(),
    };
    let path = Arc::new(path);
    // Seed-major: the first seed's runs of every controller come first.
    let runs: Vec<(u64, ControllerParams)> = seeds.iter().flat_map(|&s| params.iter().map(move |p| (s, p.clone()))).collect();
    let n = runs.len();
    let ids = start_batch(&st, req.path_id, runs, (terrain, plant), orchard, path).await?;
    let batch = ids[0];
    let (t, pl) = (json!(terrain), json!(plant));
    let detail =
        format!("{n} runs: {} controllers × {} seeds, {} terrain, {} plant", params.len(), seeds.len(), t.as_str().unwrap_or("?"), pl.as_str().unwrap_or("?"));
    audit::record(&st.pool, &a, Action::SimulationStart, Target::trial(batch).detail(detail)).await;
    Ok((StatusCode::ACCEPTED, ApiJson(SimulationsQueued { trial_ids: ids, batch, seeds, status: TrialStatus::Queued })))
}

/// The answer to `POST /api/v1/simulations`: the queued trials.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct SimulationsQueued {
    /// One trial per controller and seed, in that order.
    pub trial_ids: Vec<i64>,
    /// The batch's id (its first trial's), for `GET /api/v1/trials?batch=`.
    pub batch: i64,
    pub seeds: Vec<u64>,
    pub status: TrialStatus,
}
