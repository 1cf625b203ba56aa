//! `/api/v1/operators`: named accounts (admin only). An account is listed
//! without its password hash. Changing a password or role, or removing the
//! account, ends its sessions. The last admin can be neither demoted nor
//! removed (nobody could manage accounts).

use crate::accounts::{check_name, check_password, hash_password, hashing};
use crate::api::extract::Admin;
use crate::audit::{self, Action, Target};
use crate::auth::Role;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use crate::store::db::now;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// An account as listed.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct OperatorInfo {
    pub id: i64,
    pub name: String,
    pub role: Role,
    /// UNIX seconds.
    pub created_at: f64,
}

/// `POST /api/v1/operators`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateOperator {
    /// 1–64 characters: letters, digits, spaces, `.`, `_`, `-`.
    pub name: String,
    /// `viewer`, `operator` or `admin`.
    #[schema(value_type = Role)]
    pub role: String,
    /// 8–256 characters.
    pub password: String,
}

/// `PATCH /api/v1/operators/{id}`: any of the two.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UpdateOperator {
    #[serde(default)]
    #[schema(value_type = Option<Role>)]
    pub role: Option<String>,
    #[serde(default)]
    pub password: Option<String>,
}

type Row = (i64, String, String, f64);

/// A role named in a request, with the field named when it is not one.
fn role_of(s: &str) -> ApiResult<Role> {
    Role::parse(s).ok_or_else(|| ApiError::Invalid(format!("`role`: `{}` is not viewer, operator or admin", crate::error::clip(s))))
}

fn info((id, name, role, created_at): Row) -> OperatorInfo {
    OperatorInfo { id, name, role: Role::parse(&role).unwrap_or(Role::Viewer), created_at }
}

async fn one(st: &AppState, id: i64) -> ApiResult<OperatorInfo> {
    let row: Option<Row> = sqlx::query_as("SELECT id, name, role, created_at FROM operators WHERE id = $1").bind(id).fetch_optional(&st.pool).await?;
    row.map(info).ok_or_else(|| ApiError::NotFound(format!("no operator {id}")))
}

#[utoipa::path(get, path = "/api/v1/operators", tag = "operators", responses((status = 200, description = "Every account", body = [OperatorInfo])))]
pub async fn list(_: Admin, State(st): State<AppState>) -> ApiResult<ApiJson<Vec<OperatorInfo>>> {
    let rows: Vec<Row> = sqlx::query_as("SELECT id, name, role, created_at FROM operators ORDER BY id").fetch_all(&st.pool).await?;
    Ok(ApiJson(rows.into_iter().map(info).collect()))
}

#[utoipa::path(post, path = "/api/v1/operators", tag = "operators", request_body = CreateOperator, responses((status = 201, description = "Created", body = OperatorInfo), (status = 409, description = "The name is taken", body = crate::error::ErrorBody)))]
pub async fn create(Admin(a): Admin, State(st): State<AppState>, ApiJson(req): ApiJson<CreateOperator>) -> ApiResult<(StatusCode, ApiJson<OperatorInfo>)> {
    let name = check_name(&req.name)?.to_string();
    let role = role_of(&req.role)?;
    check_password(&req.password)?;
    let taken: Option<(i64,)> = sqlx::query_as("SELECT id FROM operators WHERE name = $1").bind(&name).fetch_optional(&st.pool).await?;
    if taken.is_some() {
        return Err(ApiError::Conflict(format!("`name`: an operator named {name} exists")));
    }
    let p = req.password;
    let phc = hashing(move || hash_password(&p)).await??;
    let id = sqlx::query_scalar::<_, i64>("INSERT INTO operators (name, role, password_hash, created_at) VALUES ($1, $2, $3, $4) RETURNING id")
        .bind(&name)
        .bind(role.as_str())
        .bind(phc)
        .bind(now())
        .fetch_one(&st.pool)
        .await
        .map_err(|e| match e {
            sqlx::Error::Database(d) if d.is_unique_violation() => ApiError::Conflict(format!("`name`: an operator named {name} exists")),
            e => e.into(),
        })?;
    audit::record(&st.pool, &a, Action::OperatorCreate, Target::default().detail(format!("{name} as {}", role.as_str()))).await;
    Ok((StatusCode::CREATED, ApiJson(one(&st, id).await?)))
}

/// Refuses a change that would leave no admin. Called inside the change's
/// write transaction ([`crate::store::db::begin_write`], which serialises every
/// such transaction), so that two changes at once cannot both pass it.
async fn keep_an_admin(tx: &mut crate::store::db::Tx, id: i64) -> ApiResult<()> {
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM operators WHERE role = 'admin' AND id <> $1").bind(id).fetch_one(&mut **tx).await?;
    if n == 0 {
        return Err(ApiError::Conflict(format!("operator {id} is the last admin; make another admin first")));
    }
    Ok(())
}

/// One account, read inside a transaction.
async fn one_in(tx: &mut crate::store::db::Tx, id: i64) -> ApiResult<OperatorInfo> {
    let row: Option<Row> = sqlx::query_as("SELECT id, name, role, created_at FROM operators WHERE id = $1").bind(id).fetch_optional(&mut **tx).await?;
    row.map(info).ok_or_else(|| ApiError::NotFound(format!("no operator {id}")))
}

/// Every field is checked before anything is applied; the change, the end
/// of the account's sessions and the audit entry commit together.
#[utoipa::path(patch, path = "/api/v1/operators/{id}", tag = "operators", params(("id" = i64, Path, description = "Operator id")), request_body = UpdateOperator, responses((status = 200, description = "Updated; the account's sessions ended", body = OperatorInfo), (status = 404, description = "No such operator", body = crate::error::ErrorBody), (status = 409, description = "The last admin", body = crate::error::ErrorBody)))]
pub async fn update(
    Admin(a): Admin,
    State(st): State<AppState>,
    Path(id): Path<i64>,
    ApiJson(req): ApiJson<UpdateOperator>,
) -> ApiResult<ApiJson<OperatorInfo>> {
    if req.role.is_none() && req.password.is_none() {
        return Err(ApiError::Invalid("`role` or `password`: give at least one".into()));
    }
    let role = req.role.as_deref().map(role_of).transpose()?;
    if let Some(p) = &req.password {
        check_password(p)?;
    }
    one(&st, id).await?;
    let phc = match req.password {
        Some(p) => Some(hashing(move || hash_password(&p)).await??),
        None => None,
    };
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let before = one_in(&mut tx, id).await?;
    let mut changes = Vec::new();
    if let Some(role) = role.filter(|r| *r != before.role) {
        if before.role == Role::Admin {
            keep_an_admin(&mut tx, id).await?;
        }
        sqlx::query("UPDATE operators SET role = $1 WHERE id = $2").bind(role.as_str()).bind(id).execute(&mut *tx).await?;
        changes.push(format!("role {} → {}", before.role.as_str(), role.as_str()));
    }
    if let Some(phc) = phc {
        sqlx::query("UPDATE operators SET password_hash = $1 WHERE id = $2").bind(phc).bind(id).execute(&mut *tx).await?;
        changes.push("password".into());
    }
    sqlx::query("DELETE FROM sessions WHERE operator_id = $1").bind(id).execute(&mut *tx).await?;
    let detail = format!("{}: {}", before.name, if changes.is_empty() { "no change".to_string() } else { changes.join(", ") });
    audit::write(&mut *tx, now(), &a, Action::OperatorUpdate, Target::default().detail(detail)).await?;
    tx.commit().await?;
    st.known.forget_all();
    Ok(ApiJson(one(&st, id).await?))
}

#[utoipa::path(delete, path = "/api/v1/operators/{id}", tag = "operators", params(("id" = i64, Path, description = "Operator id")), responses((status = 204, description = "Removed; its sessions ended"), (status = 404, description = "No such operator", body = crate::error::ErrorBody), (status = 409, description = "The last admin", body = crate::error::ErrorBody)))]
pub async fn delete(Admin(a): Admin, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<StatusCode> {
    let mut tx = crate::store::db::begin_write(&st.pool).await?;
    let before = one_in(&mut tx, id).await?;
    if before.role == Role::Admin {
        keep_an_admin(&mut tx, id).await?;
    }
    sqlx::query("DELETE FROM sessions WHERE operator_id = $1").bind(id).execute(&mut *tx).await?;
    sqlx::query("DELETE FROM operators WHERE id = $1").bind(id).execute(&mut *tx).await?;
    audit::write(&mut *tx, now(), &a, Action::OperatorDelete, Target::default().detail(before.name)).await?;
    tx.commit().await?;
    st.known.forget_all();
    Ok(StatusCode::NO_CONTENT)
}
