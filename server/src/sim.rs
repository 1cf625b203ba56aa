//! Simulations: controllers on a path, run in-process against the mock
//! motors with `aros_agent::trial`, stored as trials with their 25 Hz
//! telemetry and metrics. No robot is needed.
//!
//! Every controller's parameters are validated before anything starts. Runs
//! share the cores through a semaphore. A trial stopped while it runs keeps
//! its `stopped` status and its results are discarded; a server that dies
//! mid-run marks its unfinished simulations `interrupted` at the next start.

use crate::api::{paths, trials};
use crate::auth::Operator;
use crate::db::now;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::orchard::Path as TrialPath;
use aros_agent::sim::{PlantKind, TerrainKind};
use aros_agent::trial::{run_trial_on, TrialConfig, TrialResult};
use axum::extract::State;
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::{json, Value};
use std::sync::Arc;

#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum ControllerSpec {
    Name(String),
    WithParams {
        controller: String,
        #[serde(default)]
        params: Value,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSimulation {
    pub path_id: i64,
    pub controllers: Vec<ControllerSpec>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub terrain: Option<String>,
    #[serde(default)]
    pub plant: Option<String>,
}

/// Validated (seed, terrain, plant) of a request; defaults 1, soft, dynamic.
pub fn resolve_field(seed: Option<u64>, terrain: Option<&str>, plant: Option<&str>) -> Result<(u64, TerrainKind, PlantKind), ApiError> {
    let terrain = terrain.unwrap_or("soft").parse().map_err(|e: String| ApiError::Invalid(format!("`terrain`: {e}")))?;
    let plant = plant.unwrap_or("dynamic").parse().map_err(|e: String| ApiError::Invalid(format!("`plant`: {e}")))?;
    Ok((seed.unwrap_or(1), terrain, plant))
}

#[utoipa::path(post, path = "/api/v1/simulations", tag = "simulations", request_body(content = serde_json::Value, description = "`{path_id, controllers: [name | {controller, params}], seed?, terrain?, plant?}`"), responses((status = 202, description = "Trial ids; results are stored as trials", body = serde_json::Value), (status = 422, description = "Unknown controller or invalid parameter", body = serde_json::Value)))]
pub async fn create(_: Operator, State(st): State<AppState>, ApiJson(req): ApiJson<CreateSimulation>) -> ApiResult<(StatusCode, ApiJson<Value>)> {
    if req.controllers.is_empty() || req.controllers.len() > 12 {
        return Err(ApiError::Invalid(format!("`controllers`: 1 to 12 entries, got {}", req.controllers.len())));
    }
    let (seed, terrain, plant) = resolve_field(req.seed, req.terrain.as_deref(), req.plant.as_deref())?;
    let mut params = Vec::new();
    for (i, c) in req.controllers.iter().enumerate() {
        let (name, overrides) = match c {
            ControllerSpec::Name(n) => (n.as_str(), Value::Null),
            ControllerSpec::WithParams { controller, params } => (controller.as_str(), params.clone()),
        };
        let kind: ControllerKind = name.parse().map_err(|e: aros_agent::control::ParamError| ApiError::Invalid(format!("`controllers[{i}]`: {e}")))?;
        params.push(ControllerParams::from_json(kind, &overrides).map_err(|e| ApiError::Invalid(format!("`controllers[{i}].params`: {e}")))?);
    }
    let (_, _, _, path) = paths::load(&st, req.path_id).await?;
    let path = Arc::new(path);
    let config = json!({"seed": seed, "terrain": terrain, "plant": plant});
    let mut ids = Vec::new();
    for p in &params {
        let id =
            sqlx::query("INSERT INTO trials (kind, path_id, controller, params, config, status, created_at) VALUES ('simulation', ?, ?, ?, ?, 'queued', ?)")
                .bind(req.path_id)
                .bind(p.kind().name())
                .bind(serde_json::to_string(p).unwrap_or_default())
                .bind(config.to_string())
                .bind(now())
                .execute(&st.pool)
                .await?
                .last_insert_rowid();
        ids.push(id);
    }
    for (id, p) in ids.iter().copied().zip(params) {
        let cfg = TrialConfig { controller: p, seed, terrain, plant, ..Default::default() };
        tokio::spawn(run_one(st.clone(), id, cfg, path.clone()));
    }
    Ok((StatusCode::ACCEPTED, ApiJson(json!({"trial_ids": ids, "status": "queued"}))))
}

async fn run_one(st: AppState, id: i64, cfg: TrialConfig, path: Arc<TrialPath>) {
    let Ok(_slot) = st.sim_slots.clone().acquire_owned().await else {
        return;
    };
    let started =
        sqlx::query("UPDATE trials SET status = 'running', started_at = ? WHERE id = ? AND status = 'queued'").bind(now()).bind(id).execute(&st.pool).await;
    if !matches!(started, Ok(r) if r.rows_affected() == 1) {
        return; // stopped before it started
    }
    let result = tokio::task::spawn_blocking(move || run_trial_on(&cfg, &path, &mut |_| {})).await;
    let outcome = match result {
        Ok(Ok(r)) => store(&st, id, &r).await.map_err(|e| e.to_string()),
        Ok(Err(e)) => Err(e.to_string()),
        Err(e) => Err(format!("simulation task failed: {e}")),
    };
    if let Err(e) = outcome {
        let _ = sqlx::query("UPDATE trials SET status = 'failed', error = ?, finished_at = ? WHERE id = ? AND status = 'running'")
            .bind(e)
            .bind(now())
            .bind(id)
            .execute(&st.pool)
            .await;
    }
}

/// Stores telemetry and metrics in one transaction, unless the trial was stopped.
pub async fn store(st: &AppState, id: i64, r: &TrialResult) -> Result<(), sqlx::Error> {
    // IMMEDIATE: take the write lock up front, so two writers never both
    // hold read locks and deadlock on the upgrade (SQLITE_BUSY).
    let mut tx = st.pool.begin_with("BEGIN IMMEDIATE").await?;
    let (status,): (String,) = sqlx::query_as("SELECT status FROM trials WHERE id = ?").bind(id).fetch_one(&mut *tx).await?;
    if status != "running" {
        return Ok(());
    }
    for (seq, rec) in r.records.iter().enumerate() {
        sqlx::query("INSERT OR IGNORE INTO telemetry (trial_id, seq, t, sample) VALUES (?, ?, ?, ?)")
            .bind(id)
            .bind(seq as i64)
            .bind(rec.t)
            .bind(serde_json::to_string(rec).unwrap_or_default())
            .execute(&mut *tx)
            .await?;
    }
    sqlx::query("UPDATE trials SET status = 'completed', metrics = ?, finished_at = ? WHERE id = ?")
        .bind(serde_json::to_string(&r.metrics).unwrap_or_default())
        .bind(now())
        .bind(id)
        .execute(&mut *tx)
        .await?;
    tx.commit().await
}

/// Marks simulations left unfinished by a previous process as interrupted.
pub async fn recover_interrupted(st: &AppState) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE trials SET status = 'interrupted', error = 'the server stopped while this simulation ran', finished_at = ? WHERE kind = 'simulation' AND status IN ('queued', 'running')")
        .bind(now())
        .execute(&st.pool)
        .await?;
    Ok(())
}

/// Waits until a trial leaves queued/running (for tests and scripts).
pub async fn wait_finished(st: &AppState, id: i64, timeout: std::time::Duration) -> ApiResult<Value> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let t = trials::load(st, id).await?;
        if !matches!(t["status"].as_str(), Some("queued" | "running")) || tokio::time::Instant::now() > deadline {
            return Ok(t);
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
}
