//! Simulations: controllers on a path, run in-process against the mock
//! motors with `aros_agent::trial`, stored as trials with their 25 Hz
//! telemetry and metrics. No robot is needed. And [`demo`]: the demo fleet
//! of simulated robots, agents in-process over loopback.
//!
//! Every controller's parameters are validated before anything starts. Runs
//! share the cores through a semaphore, behind a queue of at most
//! [`crate::trials::queue::MAX_WAITING`] runs; a full queue answers 503 with `Retry-After`. A
//! trial stopped while it waits or runs is cancelled at once (the run checks
//! its flag every simulated second) and keeps its `stopped` status. A run
//! that a safety stop ended early is `failed`, with the reason. Telemetry
//! is written as compact blocks of up to 1000 samples, one short
//! transaction each, so a simulation never holds the write lock for long. A server that dies mid-run marks its
//! unfinished simulations `interrupted` at the next start.

pub mod demo;

use crate::state::AppState;
use crate::store::db::now;
use crate::trials::lifecycle::{Event, TrialStatus};
use crate::trials::queue::{Cancel, QueueFull};
use crate::trials::settings::TrialSettings;
use aros_agent::control::ControllerParams;
use aros_agent::orchard::Path as TrialPath;
use aros_agent::sim::{PlantKind, TerrainKind};
use aros_agent::trial::{run_trial_cancellable, TrialConfig, TrialResult};
use std::sync::Arc;

/// Why a run failed; stored as its trial's `error`.
#[derive(Debug, thiserror::Error)]
enum RunError {
    #[error("{0}")]
    Store(sqlx::Error),
    #[error("{0}")]
    Params(aros_agent::control::ParamError),
    #[error("simulation task failed: {0}")]
    Task(tokio::task::JoinError),
}

/// Why a batch did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Full(#[from] QueueFull),
    #[error(transparent)]
    Storage(#[from] sqlx::Error),
}

/// Queues `runs` (seed, parameters) of `path` in `orchard` on the mock
/// motors as one batch: every trial stored queued in one transaction, or
/// none, and each run started as a slot frees. Returns the trials' ids;
/// the first is the batch's.
pub async fn start_batch(
    st: &AppState,
    path_id: i64,
    runs: Vec<(u64, ControllerParams)>,
    (terrain, plant): (TerrainKind, PlantKind),
    orchard: aros_agent::orchard::Orchard,
    path: Arc<TrialPath>,
) -> Result<Vec<i64>, StartError> {
    st.sims.reserve(runs.len())?;
    // All the trials or none: a storage error gives back every reserved place.
    let ids = match insert_all(st, path_id, &runs, terrain, plant).await {
        Ok(ids) => ids,
        Err(e) => {
            st.sims.release(runs.len());
            return Err(e.into());
        }
    };
    for (id, (seed, p)) in ids.iter().copied().zip(runs) {
        spawn_run(st, id, TrialConfig { controller: p, seed, terrain, plant, orchard: orchard.clone(), ..Default::default() }, path.clone());
    }
    Ok(ids)
}

/// Inserts one queued simulation trial per run, in one transaction; the
/// runs share a batch, named by the first trial's id.
async fn insert_all(st: &AppState, path_id: i64, runs: &[(u64, ControllerParams)], terrain: TerrainKind, plant: PlantKind) -> Result<Vec<i64>, sqlx::Error> {
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let mut ids: Vec<i64> = Vec::with_capacity(runs.len());
    for (seed, p) in runs {
        let config = TrialSettings::new(*seed, terrain, plant);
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
    let outcome: Result<(), RunError> = match result {
        Ok(Ok(Some(r))) => store(st, id, &r).await.map_err(RunError::Store),
        Ok(Ok(None)) => Ok(()), // cancelled: the stop already set its status
        Ok(Err(e)) => Err(RunError::Params(e)),
        Err(e) => Err(RunError::Task(e)),
    };
    if let Err(e) = outcome {
        let to = TrialStatus::Running.apply(Event::Fail).expect("running → failed");
        let _ = sqlx::query("UPDATE trials SET status = $1, error = $2, sealed = 1, finished_at = $3 WHERE id = $4 AND status = 'running'")
            .bind(to.as_str())
            .bind(e.to_string())
            .bind(now())
            .bind(id)
            .execute(&st.pool)
            .await;
    }
}

/// Stores telemetry as compact blocks ([`crate::store::telemetry::block`]), one
/// block per short transaction, then the outcome and metrics, unless the
/// trial was stopped meanwhile. A safety stop makes it `failed` with the
/// reason; its telemetry and metrics are kept for inspection.
pub async fn store(st: &AppState, id: i64, r: &TrialResult) -> Result<(), sqlx::Error> {
    use crate::store::telemetry::block;
    let records = r.records.clone();
    let blocks = tokio::task::spawn_blocking(move || records.chunks(block::BLOCK_SAMPLES).map(block::encode).collect::<Vec<_>>())
        .await
        .map_err(|e| sqlx::Error::Protocol(format!("encoding telemetry: {e}")))?;
    for (c, (bytes, chunk)) in blocks.into_iter().zip(r.records.chunks(block::BLOCK_SAMPLES)).enumerate() {
        // IMMEDIATE: take the write lock up front, so two writers never both
        // hold read locks and deadlock on the upgrade (SQLITE_BUSY).
        let mut tx = crate::store::db::begin_write(&st.pool).await?;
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
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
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
        crate::store::ingest::set_marks(&mut tx, &[(id, r.records.len() as i64 - 1)]).await?;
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
