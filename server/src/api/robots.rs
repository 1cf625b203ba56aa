//! Robots: registered by an operator, which returns the robot's token
//! (shown once, stored hashed). The agent link that reports live status
//! arrives with `/api/v1/agent`.

use crate::api::parse_json;
use crate::auth::{generate, hash, Operator};
use crate::db::now;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::state::AppState;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Register {
    pub name: String,
}

#[utoipa::path(post, path = "/api/v1/robots", tag = "robots", request_body(content = serde_json::Value, description = "`{\"name\"}`"), responses((status = 201, description = "The robot and its token (shown once)", body = serde_json::Value), (status = 409, description = "Name taken", body = serde_json::Value)))]
pub async fn register(_: Operator, State(st): State<AppState>, ApiJson(r): ApiJson<Register>) -> ApiResult<(StatusCode, ApiJson<Value>)> {
    let name = r.name.trim();
    if name.is_empty() || name.len() > 100 || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
        return Err(ApiError::Invalid("`name`: 1–100 characters of letters, digits, - _ .".into()));
    }
    let mut tx = st.pool.begin_with("BEGIN IMMEDIATE").await?;
    let exists: Option<(i64,)> = sqlx::query_as("SELECT id FROM robots WHERE name = ?").bind(name).fetch_optional(&mut *tx).await?;
    if exists.is_some() {
        return Err(ApiError::Conflict(format!("a robot named `{name}` is already registered")));
    }
    let id = sqlx::query("INSERT INTO robots (name, created_at) VALUES (?, ?)").bind(name).bind(now()).execute(&mut *tx).await?.last_insert_rowid();
    let token = generate("aros_robot");
    sqlx::query("INSERT INTO tokens (hash, role, robot_id, label, created_at) VALUES (?, 'robot', ?, ?, ?)")
        .bind(hash(&token))
        .bind(id)
        .bind(name)
        .bind(now())
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok((StatusCode::CREATED, ApiJson(json!({"id": id, "name": name, "token": token}))))
}

fn robot_json(st: &AppState, id: i64, name: String, last_seen: Option<f64>, estop: i64, status: String) -> Value {
    json!({"id": id, "name": name, "link": if st.online(id) { "online" } else { "offline" }, "last_seen": last_seen, "estop": estop != 0, "status": parse_json(&status)})
}

/// Latching e-stop: stored, sent to the agent (which stops the motors within
/// one motor period and ends its trial), and re-sent when it reconnects.
#[utoipa::path(post, path = "/api/v1/robots/{id}/estop", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Latched; `delivered` says whether the agent was online", body = serde_json::Value)))]
pub async fn estop(_: Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Value>> {
    let n = sqlx::query("UPDATE robots SET estop = 1 WHERE id = ?").bind(id).execute(&st.pool).await?.rows_affected();
    if n == 0 {
        return Err(ApiError::NotFound(format!("no robot {id}")));
    }
    let delivered = st.send_to(id, aros_agent::link::ServerMsg::Estop);
    let _ = st.live.send(json!({"type": "estop", "robot_id": id, "estop": true}));
    let mut v = get_one(Operator, State(st), Path(id)).await?.0;
    v["delivered"] = json!(delivered);
    Ok(ApiJson(v))
}

#[utoipa::path(post, path = "/api/v1/robots/{id}/release", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Released", body = serde_json::Value)))]
pub async fn release(_: Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Value>> {
    let n = sqlx::query("UPDATE robots SET estop = 0 WHERE id = ?").bind(id).execute(&st.pool).await?.rows_affected();
    if n == 0 {
        return Err(ApiError::NotFound(format!("no robot {id}")));
    }
    st.send_to(id, aros_agent::link::ServerMsg::Release);
    let _ = st.live.send(json!({"type": "estop", "robot_id": id, "estop": false}));
    get_one(Operator, State(st), Path(id)).await
}

#[utoipa::path(get, path = "/api/v1/robots", tag = "robots", responses((status = 200, description = "Robots with live status: link, pose, fix, trial, e-stop", body = serde_json::Value)))]
pub async fn list(_: Operator, State(st): State<AppState>) -> ApiResult<ApiJson<Value>> {
    let rows: Vec<(i64, String, Option<f64>, i64, String)> =
        sqlx::query_as("SELECT id, name, last_seen, estop, status FROM robots ORDER BY id").fetch_all(&st.pool).await?;
    Ok(ApiJson(json!(rows.into_iter().map(|(a, b, c, d, e)| robot_json(&st, a, b, c, d, e)).collect::<Vec<_>>())))
}

#[utoipa::path(get, path = "/api/v1/robots/{id}", tag = "robots", params(("id" = i64, Path, description = "Robot id")), responses((status = 200, description = "Robot", body = serde_json::Value), (status = 404, description = "No such robot", body = serde_json::Value)))]
pub async fn get_one(_: Operator, State(st): State<AppState>, Path(id): Path<i64>) -> ApiResult<ApiJson<Value>> {
    let row: Option<(i64, String, Option<f64>, i64, String)> =
        sqlx::query_as("SELECT id, name, last_seen, estop, status FROM robots WHERE id = ?").bind(id).fetch_optional(&st.pool).await?;
    let (a, b, c, d, e) = row.ok_or_else(|| ApiError::NotFound(format!("no robot {id}")))?;
    Ok(ApiJson(robot_json(&st, a, b, c, d, e)))
}

/// Fleet-wide e-stop, the dashboard's always-visible button: latches every
/// robot at once (the same as `/robots/{id}/estop` on each). Release stays
/// per robot, so bringing one back is a deliberate act.
#[utoipa::path(post, path = "/api/v1/estop", tag = "robots", responses((status = 200, description = "Every robot latched; `delivered` lists the robots that were online", body = serde_json::Value)))]
pub async fn estop_all(_: Operator, State(st): State<AppState>) -> ApiResult<ApiJson<Value>> {
    let ids: Vec<(i64,)> = sqlx::query_as("UPDATE robots SET estop = 1 RETURNING id").fetch_all(&st.pool).await?;
    let mut delivered = Vec::new();
    for (id,) in &ids {
        if st.send_to(*id, aros_agent::link::ServerMsg::Estop) {
            delivered.push(*id);
        }
        let _ = st.live.send(json!({"type": "estop", "robot_id": id, "estop": true}));
    }
    Ok(ApiJson(json!({"latched": ids.iter().map(|(i,)| *i).collect::<Vec<_>>(), "delivered": delivered})))
}
