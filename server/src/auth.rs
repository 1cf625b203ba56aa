//! Bearer tokens, stored as SHA-256 hashes, with roles.
//!
//! Operators call the API and the live stream; robots only the agent link.
//! The first start creates an admin operator token (printed once), unless
//! `AROS_ADMIN_TOKEN` provides one.

use crate::db::now;
use crate::error::ApiError;
use crate::state::AppState;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use rand::Rng;
use sha2::{Digest, Sha256};
use sqlx::SqlitePool;

pub fn hash(token: &str) -> String {
    hex::encode(Sha256::digest(token.as_bytes()))
}

/// A new random token with a readable prefix.
pub fn generate(prefix: &str) -> String {
    let bytes: [u8; 24] = rand::rng().random();
    format!("{prefix}_{}", hex::encode(bytes))
}

/// Labels of the admin tokens this module creates.
const ADMIN_LABEL: &str = "admin";
const ENV_ADMIN_LABEL: &str = "admin (AROS_ADMIN_TOKEN)";

/// Makes sure an operator token exists. Returns the token if it was
/// generated now (to be printed). A token given by `AROS_ADMIN_TOKEN`
/// replaces every earlier admin token (given or generated), so changing the
/// variable and restarting rotates it; other operator tokens stay.
pub async fn ensure_admin(pool: &SqlitePool, given: Option<&str>) -> Result<Option<String>, sqlx::Error> {
    if let Some(t) = given {
        let h = hash(t.trim());
        let mut tx = pool.begin().await?;
        sqlx::query("DELETE FROM tokens WHERE role = 'operator' AND label IN (?, ?) AND hash <> ?")
            .bind(ADMIN_LABEL)
            .bind(ENV_ADMIN_LABEL)
            .bind(&h)
            .execute(&mut *tx)
            .await?;
        sqlx::query("INSERT OR IGNORE INTO tokens (hash, role, label, created_at) VALUES (?, 'operator', ?, ?)")
            .bind(&h)
            .bind(ENV_ADMIN_LABEL)
            .bind(now())
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        return Ok(None);
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM tokens WHERE role = 'operator'").fetch_one(pool).await?;
    if n > 0 {
        return Ok(None);
    }
    let t = generate("aros_op");
    sqlx::query("INSERT INTO tokens (hash, role, label, created_at) VALUES (?, 'operator', ?, ?)")
        .bind(hash(&t))
        .bind(ADMIN_LABEL)
        .bind(now())
        .execute(pool)
        .await?;
    Ok(Some(t))
}

/// Who is calling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Principal {
    Operator,
    Robot(i64),
}

/// The bearer token of a request. The scheme is case-insensitive (RFC 7235).
/// `?token=` is taken only on a WebSocket upgrade, because a browser cannot
/// set headers on a WebSocket; on REST it would leak into logs and history.
fn token_of(parts: &Parts) -> Option<&str> {
    if let Some(h) = parts.headers.get(axum::http::header::AUTHORIZATION) {
        let h = h.to_str().ok()?.trim();
        let (scheme, rest) = h.split_once(' ')?;
        return scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim()).filter(|t| !t.is_empty());
    }
    let upgrade = parts.headers.get(axum::http::header::UPGRADE).and_then(|v| v.to_str().ok()).is_some_and(|v| v.eq_ignore_ascii_case("websocket"));
    if !upgrade {
        return None;
    }
    parts.uri.query().and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token="))).filter(|t| !t.is_empty())
}

pub(crate) async fn principal(state: &AppState, parts: &Parts) -> Result<Principal, ApiError> {
    let token = token_of(parts).ok_or(ApiError::Unauthorized)?;
    let row: Option<(String, Option<i64>)> =
        sqlx::query_as("SELECT role, robot_id FROM tokens WHERE hash = ?").bind(hash(token)).fetch_optional(&state.pool).await?;
    match row {
        Some((role, _)) if role == "operator" => Ok(Principal::Operator),
        Some((_, Some(id))) => Ok(Principal::Robot(id)),
        _ => Err(ApiError::Unauthorized),
    }
}

/// Extractor: an operator token is required.
pub struct Operator;

impl FromRequestParts<AppState> for Operator {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(state, parts).await? {
            Principal::Operator => Ok(Operator),
            Principal::Robot(_) => Err(ApiError::Forbidden("robot tokens may only use the agent link".into())),
        }
    }
}

/// Extractor for long-lived sessions: an operator token, with its hash, so
/// the session can end when the token is revoked.
pub struct OperatorSession {
    pub token_hash: String,
}

impl FromRequestParts<AppState> for OperatorSession {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(state, parts).await? {
            Principal::Operator => Ok(OperatorSession { token_hash: hash(token_of(parts).unwrap_or_default()) }),
            Principal::Robot(_) => Err(ApiError::Forbidden("robot tokens may only use the agent link".into())),
        }
    }
}

/// Whether a token (by hash) is still valid.
pub async fn still_valid(pool: &SqlitePool, token_hash: &str) -> Result<bool, sqlx::Error> {
    let row: Option<(i64,)> = sqlx::query_as("SELECT id FROM tokens WHERE hash = ?").bind(token_hash).fetch_optional(pool).await?;
    Ok(row.is_some())
}
