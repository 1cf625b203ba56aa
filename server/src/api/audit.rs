//! `GET /api/v1/audit`: the audit log, newest first, paged by id.

use crate::api::extract::Viewer;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use axum::extract::{Query, State};
use serde::{Deserialize, Serialize};

/// One entry of the audit log.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AuditEntry {
    pub id: i64,
    /// UNIX seconds.
    pub at: f64,
    /// An operator's name, or `token <label>`.
    pub actor: String,
    /// The actor's role at the time.
    pub role: String,
    /// `trial_start`, `trial_stop`, `estop`, `estop_fleet`, `release`, `release_fleet`, …
    pub action: String,
    pub robot_id: Option<i64>,
    pub trial_id: Option<i64>,
    pub detail: String,
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct AuditQuery {
    /// At most this many entries (1–1000, default 200).
    pub limit: Option<i64>,
    /// Only entries older than this id (the next page).
    pub before: Option<i64>,
    /// Only this action.
    pub action: Option<String>,
}

type Row = (i64, f64, String, String, String, Option<i64>, Option<i64>, String);

#[utoipa::path(get, path = "/api/v1/audit", tag = "audit", params(AuditQuery), responses((status = 200, description = "Entries, newest first", body = [AuditEntry])))]
pub async fn list(_: Viewer, State(st): State<AppState>, Query(q): Query<AuditQuery>) -> ApiResult<ApiJson<Vec<AuditEntry>>> {
    let limit = q.limit.unwrap_or(200);
    if !(1..=1000).contains(&limit) {
        return Err(ApiError::Invalid(format!("`limit`: {limit} is not in 1–1000")));
    }
    let rows: Vec<Row> = sqlx::query_as(
        "SELECT id, at, actor, role, action, robot_id, trial_id, detail FROM audit \
         WHERE ($1 IS NULL OR id < $1) AND ($2 IS NULL OR action = $2) ORDER BY id DESC LIMIT $3",
    )
    .bind(q.before)
    .bind(q.action.as_deref())
    .bind(limit)
    .fetch_all(&st.pool)
    .await?;
    Ok(ApiJson(
        rows.into_iter()
            .map(|(id, at, actor, role, action, robot_id, trial_id, detail)| AuditEntry { id, at, actor, role, action, robot_id, trial_id, detail })
            .collect(),
    ))
}
