//! Tokens: list, issue and revoke. A token is shown once, when issued, and
//! stored as its SHA-256. Revoking a robot's token closes its agent link at
//! once; the last operator token cannot be revoked (nobody could sign in).
//! The admin token given by `AROS_ADMIN_TOKEN` is rotated by changing the
//! variable (see [`crate::auth::ensure_admin`]).

use crate::api::extract::Admin;
use crate::audit::{self, Action, Target};
use crate::auth::{generate, hash};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::store::db::now;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// A token as listed: never its secret.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TokenInfo {
    pub id: i64,
    /// `operator` or `robot`.
    pub role: String,
    pub robot_id: Option<i64>,
    pub label: String,
    /// UNIX seconds.
    pub created_at: f64,
}

/// `POST /api/v1/tokens`: an operator token, or a new token for a robot.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct IssueToken {
    /// `operator` (default) or `robot`.
    #[serde(default)]
    pub role: Option<String>,
    /// The robot, for a robot token.
    #[serde(default)]
    pub robot_id: Option<i64>,
    /// What it is for, 1–100 characters.
    pub label: String,
}

/// An issued token: the secret is shown only here.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct IssuedToken {
    #[serde(flatten)]
    pub info: TokenInfo,
    pub token: String,
}

#[utoipa::path(get, path = "/api/v1/tokens", tag = "tokens", responses((status = 200, description = "Every token, without secrets", body = [TokenInfo])))]
pub async fn list(_: Admin, State(st): State<AppState>) -> ApiResult<ApiJson<Vec<TokenInfo>>> {
    let rows: Vec<(i64, String, Option<i64>, String, f64)> =
        sqlx::query_as("SELECT id, role, robot_id, label, created_at FROM tokens ORDER BY id").fetch_all(&st.pool).await?;
    Ok(ApiJson(rows.into_iter().map(|(id, role, robot_id, label, created_at)| TokenInfo { id, role, robot_id, label, created_at }).collect()))
}

#[utoipa::path(post, path = "/api/v1/tokens", tag = "tokens", request_body = IssueToken, responses((status = 201, description = "The token, shown once", body = IssuedToken), (status = 422, description = "Invalid role, robot or label", body = crate::error::ErrorBody)))]
pub async fn issue(Admin(a): Admin, State(st): State<AppState>, ApiJson(req): ApiJson<IssueToken>) -> ApiResult<(StatusCode, ApiJson<IssuedToken>)> {
    let label = req.label.trim().to_string();
    if label.is_empty() || label.chars().count() > 100 {
        return Err(ApiError::Invalid("`label`: 1–100 characters".into()));
    }
    let role = req.role.as_deref().unwrap_or("operator");
    let robot_id = match (role, req.robot_id) {
        ("operator", None) => None,
        ("operator", Some(_)) => return Err(ApiError::Invalid("`robot_id`: only a robot token names a robot".into())),
        ("robot", Some(id)) => {
            let exists: Option<(i64,)> = sqlx::query_as("SELECT id FROM robots WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
            exists.ok_or_else(|| ApiError::Invalid(format!("`robot_id`: no robot {id}")))?;
            Some(id)
        }
        ("robot", None) => return Err(ApiError::Invalid("`robot_id`: a robot token needs its robot".into())),
        (other, _) => return Err(ApiError::Invalid(format!("`role`: `{}` is not operator or robot", crate::error::clip(other)))),
    };
    let token = generate(if robot_id.is_some() { "aros_robot" } else { "aros_op" });
    let created_at = now();
    let id = sqlx::query_scalar::<_, i64>("INSERT INTO tokens (hash, role, robot_id, label, created_at) VALUES ($1, $2, $3, $4, $5) RETURNING id")
        .bind(hash(&token))
        .bind(role)
        .bind(robot_id)
        .bind(&label)
        .bind(created_at)
        .fetch_one(&st.pool)
        .await?;
    audit::record(&st.pool, &a, Action::TokenIssue, Target { robot_id, trial_id: None, detail: format!("{role} token {label}") }).await;
    Ok((StatusCode::CREATED, ApiJson(IssuedToken { info: TokenInfo { id, role: role.into(), robot_id, label, created_at }, token })))
}

#[utoipa::path(delete, path = "/api/v1/tokens/{id}", tag = "tokens", params(("id" = i64, Path, description = "Token id")), responses((status = 204, description = "Revoked; a robot's link is closed"), (status = 404, description = "No such token", body = crate::error::ErrorBody), (status = 409, description = "The last operator token", body = crate::error::ErrorBody)))]
pub async fn revoke(Admin(a): Admin, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let row: Option<(String, Option<i64>)> = sqlx::query_as("SELECT role, robot_id FROM tokens WHERE id = $1").bind(id).fetch_optional(&mut *tx).await?;
    let (role, robot_id) = row.ok_or_else(|| ApiError::NotFound(format!("no token {id}")))?;
    if role == "operator" {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM tokens WHERE role = 'operator'").fetch_one(&mut *tx).await?;
        if n <= 1 {
            return Err(ApiError::Conflict(format!("token {id} is the last operator token; issue another before revoking it")));
        }
    }
    sqlx::query("DELETE FROM tokens WHERE id = $1").bind(id).execute(&mut *tx).await?;
    tx.commit().await?;
    st.known.forget_all();
    audit::record(&st.pool, &a, Action::TokenRevoke, Target { robot_id, trial_id: None, detail: format!("{role} token {id}") }).await;
    if let Some(robot) = robot_id {
        st.disconnect(robot, crate::link::TOKEN_REVOKED).await;
    }
    Ok(StatusCode::NO_CONTENT)
}
