//! Retention: an operator deletes a finished trial, or every finished trial
//! created before a date, with its telemetry, and the database file gives
//! the space back (SQLite's incremental vacuum; migration 0003 turns it on).
//!
//! Only a sealed trial is deleted: one whose end is settled, so that no
//! sample can arrive for it any more. A queued or running trial must be
//! stopped first, and a stopped robot trial is sealed when its agent's end
//! report (after its last samples) arrives. The telemetry goes in bounded
//! transactions of [`DELETE_CHUNK`] rows, then the trial row, so a long
//! trial's deletion never holds the write lock for more than a few
//! milliseconds against the agents' inserts.

use crate::api::extract::Admin;
use crate::audit::{self, Action, Target};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::store::db::Backend;
use crate::store::telemetry::rows;
use axum::extract::{Path, Query, State};
use serde::{Deserialize, Serialize};

/// Telemetry rows deleted per transaction.
pub const DELETE_CHUNK: i64 = 5000;

/// What a deletion removed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Deleted {
    /// Trials deleted.
    pub trials: u64,
    /// Telemetry samples deleted with them.
    pub samples: u64,
    /// Bytes the database file shrank by (the incremental vacuum's pages).
    pub freed_bytes: i64,
}

/// `DELETE /api/v1/trials?before=…`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
pub struct DeleteQuery {
    /// Delete the sealed (finished) trials created before this time [UNIX seconds].
    /// Required: a delete without it would empty the history.
    pub before: Option<f64>,
}

#[utoipa::path(delete, path = "/api/v1/trials/{id}", tag = "trials", params(("id" = i64, Path, description = "Trial id")),
    responses((status = 200, description = "Deleted, with its telemetry", body = Deleted), (status = 404, description = "No such trial", body = crate::error::ErrorBody), (status = 409, description = "Queued or running: stop it first", body = crate::error::ErrorBody)))]
pub async fn delete_one(Admin(a): Admin, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Deleted>> {
    let row: Option<(String, i64)> = sqlx::query_as("SELECT status, sealed FROM trials WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
    let (status, sealed) = row.ok_or_else(|| ApiError::NotFound(format!("no trial {id}")))?;
    let sealed = sealed != 0;
    if matches!(status.as_str(), "queued" | "running") {
        return Err(ApiError::Conflict(format!("trial {id} is {status}: stop it before deleting it")));
    }
    if !sealed {
        return Err(ApiError::Conflict(format!("trial {id} is {status} but its agent has not yet sent its last samples; delete it once it has")));
    }
    let d = delete_trials(&st, &[id]).await?;
    audit::record(&st.pool, &a, Action::TrialDelete, Target::trial(id).detail(format!("{} samples", d.samples))).await;
    Ok(ApiJson(d))
}

#[utoipa::path(delete, path = "/api/v1/trials", tag = "trials", params(DeleteQuery),
    responses((status = 200, description = "The finished trials created before `before`, deleted with their telemetry", body = Deleted), (status = 422, description = "`before` missing or not finite", body = crate::error::ErrorBody)))]
pub async fn delete_before(Admin(a): Admin, State(st): State<AppState>, Query(q): Query<DeleteQuery>) -> ApiResult<ApiJson<Deleted>> {
    let before = q.before.ok_or_else(|| ApiError::Invalid("`before`: required, UNIX seconds (a delete without it would remove every trial)".into()))?;
    if !before.is_finite() {
        return Err(ApiError::Invalid("`before`: must be a finite number of UNIX seconds".into()));
    }
    let ids: Vec<(i64,)> = sqlx::query_as("SELECT id FROM trials WHERE created_at < $1 AND sealed = 1 ORDER BY id").bind(before).fetch_all(&st.pool).await?;
    let ids: Vec<i64> = ids.into_iter().map(|(i,)| i).collect();
    let d = delete_trials(&st, &ids).await?;
    audit::record(&st.pool, &a, Action::TrialDelete, Target::default().detail(format!("{} trials created before {before}, {} samples", d.trials, d.samples)))
        .await;
    Ok(ApiJson(d))
}

/// Deletes the trials (each only if it is still finished) and their
/// telemetry, then returns the free pages to the file system.
async fn delete_trials(st: &AppState, ids: &[i64]) -> ApiResult<Deleted> {
    let size_before = file_bytes(st).await?;
    let mut out = Deleted { trials: 0, samples: 0, freed_bytes: 0 };
    for &id in ids {
        let (sealed,): (i64,) = match sqlx::query_as("SELECT sealed FROM trials WHERE id = $1").bind(id).fetch_optional(&st.pool).await? {
            Some(r) => r,
            None => continue,
        };
        if sealed == 0 {
            continue;
        }
        // Sealed: no sample can arrive any more. The compacted blocks, the
        // rows chunk by chunk, then the trial (its cascade then finds nothing).
        let (in_blocks,): (i64,) =
            sqlx::query_as("SELECT CAST(COALESCE(SUM(samples), 0) AS BIGINT) FROM telemetry_blocks WHERE trial_id = $1").bind(id).fetch_one(&st.pool).await?;
        sqlx::query("DELETE FROM telemetry_blocks WHERE trial_id = $1").bind(id).execute(&st.pool).await?;
        out.samples += in_blocks as u64;
        let mut from = 0;
        while rows::count(&mut *st.pool.acquire().await?, id, from, i64::MAX).await? > 0 {
            let mut tx = crate::store::db::begin_write(&st.pool).await?;
            out.samples += rows::delete(&mut tx, id, from, from + DELETE_CHUNK - 1).await?;
            tx.commit().await?;
            from += DELETE_CHUNK;
        }
        // The trial and any row left of it together, serialised with the
        // link's writer: on PostgreSQL no foreign key holds a row to its
        // trial (migrations/postgres/0005), so a row of a batch checked
        // before the trial was sealed, and committed since, goes here.
        let mut tx = crate::store::db::begin_write(&st.pool).await?;
        out.samples += rows::delete(&mut tx, id, i64::MIN, i64::MAX).await?;
        let gone = sqlx::query("DELETE FROM trials WHERE id = $1 AND sealed = 1").bind(id).execute(&mut *tx).await?;
        tx.commit().await?;
        out.trials += gone.rows_affected();
    }
    if out.trials > 0 {
        crate::store::db::give_back_space(&st.pool).await?;
    }
    out.freed_bytes = (size_before - file_bytes(st).await?).max(0);
    Ok(out)
}

/// The database's size [bytes]: SQLite's pages in use or free, or
/// PostgreSQL's database on disk.
async fn file_bytes(st: &AppState) -> ApiResult<i64> {
    match Backend::of_pool(&st.pool) {
        Backend::Sqlite => {
            let (pages,): (i64,) = sqlx::query_as("PRAGMA page_count").fetch_one(&st.pool).await?;
            let (size,): (i64,) = sqlx::query_as("PRAGMA page_size").fetch_one(&st.pool).await?;
            Ok(pages * size)
        }
        Backend::Postgres => Ok(sqlx::query_scalar::<_, i64>("SELECT pg_database_size(current_database())").fetch_one(&st.pool).await?),
    }
}
