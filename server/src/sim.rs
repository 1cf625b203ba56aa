//! Simulations: controllers on a path, run in-process against the mock
//! motors with `aros_agent::trial`, stored as trials with their 25 Hz
//! telemetry and metrics. No robot is needed.
//!
//! Every controller's parameters are validated before anything starts. Runs
//! share the cores through a semaphore, behind a queue of at most
//! [`MAX_WAITING`] runs; a full queue answers 503 with `Retry-After`. A
//! trial stopped while it waits or runs is cancelled at once (the run checks
//! its flag every simulated second) and keeps its `stopped` status. A run
//! that a safety stop ended early is `failed`, with the reason. Telemetry
//! is written as compact blocks of up to 1000 samples, one short
//! transaction each, so a simulation never holds the write lock for long. A server that dies mid-run marks its
//! unfinished simulations `interrupted` at the next start.

use crate::api::paths;
use crate::audit::{self, Action, Target};
use crate::auth::Operator;
use crate::db::now;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::lifecycle::{Event, TrialStatus};
use crate::sim_queue::Cancel;
use crate::state::AppState;
use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::orchard::Path as TrialPath;
use aros_agent::sim::{PlantKind, TerrainKind};
use aros_agent::trial::{run_trial_cancellable, TrialConfig, TrialResult};
use axum::extract::State;
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::json;
use std::sync::Arc;

pub use crate::sim_queue::MAX_WAITING;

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

/// Validated (seed, terrain, plant) of a request; defaults 1, soft, dynamic.
pub fn resolve_field(seed: Option<u64>, terrain: Option<&str>, plant: Option<&str>) -> Result<(u64, TerrainKind, PlantKind), ApiError> {
    let terrain = terrain.unwrap_or("soft").parse().map_err(|e: String| ApiError::Invalid(format!("`terrain`: {e}")))?;
    let plant = plant.unwrap_or("dynamic").parse().map_err(|e: String| ApiError::Invalid(format!("`plant`: {e}")))?;
    Ok((seed.unwrap_or(1), terrain, plant))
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
    let (_, terrain, plant) = resolve_field(req.seed, req.terrain.as_deref(), req.plant.as_deref())?;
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
    let (_, orchard_id, _, path) = paths::load(&st, req.path_id).await?;
    // The world is the path's orchard (its trees, terrain extent and map
    // frame); a path uploaded without one drives in the demo orchard.
    let orchard = match orchard_id {
        Some(id) => crate::api::orchards::load(&st, id).await?,
        None => aros_agent::orchard::Orchard::simcoe(),
    };
    let path = Arc::new(path);
    // Seed-major: the first seed's runs of every controller come first.
    let runs: Vec<(u64, ControllerParams)> = seeds.iter().flat_map(|&s| params.iter().map(move |p| (s, p.clone()))).collect();
    st.sims.reserve(runs.len())?;
    // All the trials or none: a storage error gives back every reserved place.
    let ids = match insert_all(&st, req.path_id, &runs, terrain, plant).await {
        Ok(ids) => ids,
        Err(e) => {
            st.sims.release(runs.len());
            return Err(e.into());
        }
    };
    let batch = ids[0];
    let (t, pl) = (json!(terrain), json!(plant));
    let detail = format!(
        "{} runs: {} controllers × {} seeds, {} terrain, {} plant",
        runs.len(),
        params.len(),
        seeds.len(),
        t.as_str().unwrap_or("?"),
        pl.as_str().unwrap_or("?")
    );
    audit::record(&st.pool, &a, Action::SimulationStart, Target::trial(batch).detail(detail)).await;
    for (id, (seed, p)) in ids.iter().copied().zip(runs) {
        spawn_run(&st, id, TrialConfig { controller: p, seed, terrain, plant, orchard: orchard.clone(), ..Default::default() }, path.clone());
    }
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

/// Inserts one queued simulation trial per run, in one transaction; the
/// runs share a batch, named by the first trial's id.
async fn insert_all(st: &AppState, path_id: i64, runs: &[(u64, ControllerParams)], terrain: TerrainKind, plant: PlantKind) -> Result<Vec<i64>, sqlx::Error> {
    let mut tx = crate::db::begin_write(&st.pool).await?;
    let mut ids: Vec<i64> = Vec::with_capacity(runs.len());
    for (seed, p) in runs {
        let config = crate::api::trials::TrialConfig::new(*seed, terrain, plant);
        let id = sqlx::query_scalar::<_, i64>(
            "INSERT INTO trials (kind, path_id, controller, params, config, status, created_at, batch) VALUES ('simulation', $1, $2, $3, $4, 'queued', $5, $6) RETURNING id",
        )
        .bind(path_id)
        .bind(p.kind().name())
        .bind(serde_json::to_string(p).unwrap_or_default())
        .bind(config.to_text())
        .bind(now())
        .bind(ids.first().copied())
        .fetch_one(&mut *tx)
        .await?;
        if ids.is_empty() {
            sqlx::query("UPDATE trials SET batch = id WHERE id = $1").bind(id).execute(&mut *tx).await?;
        }
        ids.push(id);
    }
    tx.commit().await?;
    Ok(ids)
}

fn spawn_run(st: &AppState, id: i64, cfg: TrialConfig, path: Arc<TrialPath>) {
    let cancel = st.sims.register(id);
    let st = st.clone();
    tokio::spawn(async move {
        run_one(&st, id, cfg, path, &cancel).await;
        st.sims.finish(id);
    });
}

async fn run_one(st: &AppState, id: i64, cfg: TrialConfig, path: Arc<TrialPath>, cancel: &Arc<Cancel>) {
    let Some(_slot) = st.sims.slot(cancel).await else {
        return; // cancelled while it waited
    };
    let next = TrialStatus::Queued.apply(Event::Started).expect("queued → running");
    let started = sqlx::query("UPDATE trials SET status = $1, started_at = $2 WHERE id = $3 AND status = 'queued'")
        .bind(next.as_str())
        .bind(now())
        .bind(id)
        .execute(&st.pool)
        .await;
    if !matches!(started, Ok(r) if r.rows_affected() == 1) {
        return; // stopped before it started
    }
    let flag = cancel.clone();
    let result = tokio::task::spawn_blocking(move || run_trial_cancellable(&cfg, &path, &mut |_| {}, &flag.flag)).await;
    let outcome = match result {
        Ok(Ok(Some(r))) => store(st, id, &r).await.map_err(|e| e.to_string()),
        Ok(Ok(None)) => Ok(()), // cancelled: the stop already set its status
        Ok(Err(e)) => Err(e.to_string()),
        Err(e) => Err(format!("simulation task failed: {e}")),
    };
    if let Err(e) = outcome {
        let to = TrialStatus::Running.apply(Event::Fail).expect("running → failed");
        let _ = sqlx::query("UPDATE trials SET status = $1, error = $2, sealed = 1, finished_at = $3 WHERE id = $4 AND status = 'running'")
            .bind(to.as_str())
            .bind(e)
            .bind(now())
            .bind(id)
            .execute(&st.pool)
            .await;
    }
}

/// Stores telemetry as compact blocks ([`crate::telemetry::block`]), one
/// block per short transaction, then the outcome and metrics, unless the
/// trial was stopped meanwhile. A safety stop makes it `failed` with the
/// reason; its telemetry and metrics are kept for inspection.
pub async fn store(st: &AppState, id: i64, r: &TrialResult) -> Result<(), sqlx::Error> {
    use crate::telemetry::block;
    let records = r.records.clone();
    let blocks = tokio::task::spawn_blocking(move || records.chunks(block::BLOCK_SAMPLES).map(block::encode).collect::<Vec<_>>())
        .await
        .map_err(|e| sqlx::Error::Protocol(format!("encoding telemetry: {e}")))?;
    for (c, (bytes, chunk)) in blocks.into_iter().zip(r.records.chunks(block::BLOCK_SAMPLES)).enumerate() {
        // IMMEDIATE: take the write lock up front, so two writers never both
        // hold read locks and deadlock on the upgrade (SQLITE_BUSY).
        let mut tx = crate::db::begin_write(&st.pool).await?;
        let (status,): (String,) = sqlx::query_as("SELECT status FROM trials WHERE id = $1").bind(id).fetch_one(&mut *tx).await?;
        if status != "running" {
            return Ok(());
        }
        sqlx::query("INSERT INTO telemetry_blocks (trial_id, first_seq, samples, bytes) VALUES ($1, $2, $3, $4) ON CONFLICT DO NOTHING")
            .bind(id)
            .bind((c * block::BLOCK_SAMPLES) as i64)
            .bind(chunk.len() as i64)
            .bind(bytes)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
    }
    let (state, error) = match r.stop {
        None => (aros_agent::link::TrialState::Completed, None),
        Some(s) => {
            let t = r.records.last().map(|x| x.t).unwrap_or(0.0);
            (aros_agent::link::TrialState::Failed, Some(format!("safety stop at t = {t:.2} s after {} samples: {s}", r.records.len())))
        }
    };
    let to = TrialStatus::Running.apply(Event::Ended(state)).expect("running → end");
    let mut tx = crate::db::begin_write(&st.pool).await?;
    let ended = sqlx::query(
        "UPDATE trials SET status = $1, error = $2, metrics = $3, sealed = 1, compacted = 1, finished_at = $4 WHERE id = $5 AND status = 'running'",
    )
    .bind(to.as_str())
    .bind(error)
    .bind(serde_json::to_string(&r.metrics).unwrap_or_default())
    .bind(now())
    .bind(id)
    .execute(&mut *tx)
    .await?;
    if ended.rows_affected() == 1 && !r.records.is_empty() {
        crate::ingest::set_marks(&mut tx, &[(id, r.records.len() as i64 - 1)]).await?;
    }
    tx.commit().await?;
    Ok(())
}

/// Marks simulations left unfinished by a previous process as interrupted.
pub async fn recover_interrupted(st: &AppState) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE trials SET status = 'interrupted', error = 'the server stopped while this simulation ran', sealed = 1, finished_at = $1 WHERE kind = 'simulation' AND status IN ('queued', 'running')")
        .bind(now())
        .execute(&st.pool)
        .await?;
    Ok(())
}
