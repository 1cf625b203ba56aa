//! The server end of the agent link (`/api/v1/agent`, protocol v1, see
//! `aros_agent::link`): robot-token authentication, telemetry stored exactly
//! once per (trial, seq) and acknowledged, trial lifecycle from the agent's
//! reports, live status for dashboards. Metrics of a finished robot trial
//! are computed here from the stored telemetry with the CLI's code.

use crate::auth::{principal, Principal};
use crate::db::now;
use crate::error::ApiError;
use crate::state::AppState;
use aros_agent::link::{AgentMsg, ServerMsg, TrialReport, TrialState, PROTOCOL_VERSION};
use aros_agent::trial::{TickRecord, MOTOR_DT};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{FromRequestParts, State};
use axum::http::request::Parts;
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::sync::atomic::{AtomicU64, Ordering};

/// Largest agent message.
pub const MAX_MESSAGE: usize = 4 << 20;
static CONNECTION: AtomicU64 = AtomicU64::new(1);

pub struct Robot(pub i64);

impl FromRequestParts<AppState> for Robot {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        match principal(state, parts).await? {
            Principal::Robot(id) => Ok(Robot(id)),
            Principal::Operator => Err(ApiError::Forbidden("the agent link takes a robot token".into())),
        }
    }
}

#[utoipa::path(get, path = "/api/v1/agent", tag = "agent link", description = "WebSocket, robot token. Protocol v1, see `aros_agent::link`.", responses((status = 101, description = "Switching to WebSocket"), (status = 403, description = "Not a robot token", body = serde_json::Value)))]
pub async fn agent_ws(Robot(robot_id): Robot, State(st): State<AppState>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(MAX_MESSAGE).on_upgrade(move |socket| handle(st, robot_id, socket))
}

async fn handle(st: AppState, robot_id: i64, socket: WebSocket) {
    let (mut tx, mut rx) = socket.split();
    let (out, mut out_rx) = tokio::sync::mpsc::unbounded_channel::<ServerMsg>();
    let conn = CONNECTION.fetch_add(1, Ordering::Relaxed);
    st.agents.lock().expect("agents lock").insert(robot_id, (conn, out.clone()));
    let _ = st.live.send(json!({"type": "robot", "robot_id": robot_id, "link": "online"}));
    let writer = tokio::spawn(async move {
        while let Some(m) = out_rx.recv().await {
            let Ok(text) = serde_json::to_string(&m) else {
                continue;
            };
            if tx.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    });
    while let Some(Ok(msg)) = rx.next().await {
        let text = match msg {
            Message::Text(t) => t,
            Message::Close(_) => break,
            _ => continue,
        };
        let parsed: Result<AgentMsg, _> = serde_json::from_str(&text);
        match parsed {
            Ok(m) => {
                if let Err(e) = on_message(&st, robot_id, m, &out).await {
                    let _ = out.send(ServerMsg::Error { message: e });
                }
            }
            Err(e) => {
                let _ = out.send(ServerMsg::Error { message: format!("cannot parse message: {e}") });
            }
        }
    }
    {
        let mut agents = st.agents.lock().expect("agents lock");
        if agents.get(&robot_id).is_some_and(|(c, _)| *c == conn) {
            agents.remove(&robot_id);
        }
    }
    writer.abort();
    let _ = st.live.send(json!({"type": "robot", "robot_id": robot_id, "link": "offline"}));
}

async fn trial_owner(st: &AppState, trial_id: i64) -> Result<Option<(Option<i64>, String)>, String> {
    sqlx::query_as("SELECT robot_id, status FROM trials WHERE id = ?").bind(trial_id).fetch_optional(&st.pool).await.map_err(|e| e.to_string())
}

/// Highest seq such that 0..=seq are all stored.
async fn contiguous_upto(st: &AppState, trial_id: i64) -> Result<Option<u64>, String> {
    let (first_gap,): (Option<i64>,) = sqlx::query_as(
        "SELECT MIN(t.seq + 1) FROM telemetry t WHERE t.trial_id = ?1 AND NOT EXISTS (SELECT 1 FROM telemetry u WHERE u.trial_id = ?1 AND u.seq = t.seq + 1)",
    )
    .bind(trial_id)
    .fetch_one(&st.pool)
    .await
    .map_err(|e| e.to_string())?;
    let (has_zero,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM telemetry WHERE trial_id = ? AND seq = 0").bind(trial_id).fetch_one(&st.pool).await.map_err(|e| e.to_string())?;
    Ok(match (has_zero, first_gap) {
        (0, _) | (_, None) => None,
        (_, Some(g)) => Some((g - 1) as u64),
    })
}

async fn on_message(st: &AppState, robot_id: i64, m: AgentMsg, out: &tokio::sync::mpsc::UnboundedSender<ServerMsg>) -> Result<(), String> {
    match m {
        AgentMsg::Hello { protocol, robot, capabilities } => {
            if protocol != PROTOCOL_VERSION {
                return Err(format!("protocol {protocol} is not supported; this server speaks {PROTOCOL_VERSION}"));
            }
            sqlx::query("UPDATE robots SET last_seen = ? WHERE id = ?").bind(now()).bind(robot_id).execute(&st.pool).await.map_err(|e| e.to_string())?;
            let _ = st.live.send(json!({"type": "hello", "robot_id": robot_id, "robot": robot, "capabilities": capabilities}));
            // A robot that reconnects while e-stopped gets the latch again.
            let (estop,): (i64,) =
                sqlx::query_as("SELECT estop FROM robots WHERE id = ?").bind(robot_id).fetch_one(&st.pool).await.map_err(|e| e.to_string())?;
            if estop != 0 {
                let _ = out.send(ServerMsg::Estop);
            }
        }
        AgentMsg::Telemetry { trial_id, samples } => {
            match trial_owner(st, trial_id).await? {
                Some((Some(owner), _)) if owner == robot_id => {}
                _ => return Err(format!("trial {trial_id} is not a trial of this robot")),
            }
            let mut tx = st.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| e.to_string())?;
            for s in &samples {
                sqlx::query("INSERT OR IGNORE INTO telemetry (trial_id, seq, t, sample) VALUES (?, ?, ?, ?)")
                    .bind(trial_id)
                    .bind(s.seq as i64)
                    .bind(s.record.t)
                    .bind(serde_json::to_string(&s.record).unwrap_or_default())
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| e.to_string())?;
            }
            sqlx::query("UPDATE trials SET status = 'running', started_at = COALESCE(started_at, ?) WHERE id = ? AND status = 'queued'")
                .bind(now())
                .bind(trial_id)
                .execute(&mut *tx)
                .await
                .map_err(|e| e.to_string())?;
            tx.commit().await.map_err(|e| e.to_string())?;
            if let Some(upto) = contiguous_upto(st, trial_id).await? {
                let _ = out.send(ServerMsg::Ack { trial_id, upto });
            }
        }
        AgentMsg::Status { live, trial } => {
            let status = serde_json::to_string(&live).unwrap_or_default();
            sqlx::query("UPDATE robots SET last_seen = ?, status = ? WHERE id = ?")
                .bind(now())
                .bind(status)
                .bind(robot_id)
                .execute(&st.pool)
                .await
                .map_err(|e| e.to_string())?;
            let _ = st.live.send(json!({"type": "status", "robot_id": robot_id, "live": live}));
            if let Some(r) = trial {
                on_report(st, robot_id, r, out).await?;
            }
        }
    }
    Ok(())
}

async fn on_report(st: &AppState, robot_id: i64, r: TrialReport, out: &tokio::sync::mpsc::UnboundedSender<ServerMsg>) -> Result<(), String> {
    let Some((Some(owner), status)) = trial_owner(st, r.trial_id).await? else {
        return Err(format!("unknown trial {}", r.trial_id));
    };
    if owner != robot_id {
        return Err(format!("trial {} is not a trial of this robot", r.trial_id));
    }
    if r.state == TrialState::Running {
        return Ok(());
    }
    let total = r.total_samples.unwrap_or(0);
    let upto = contiguous_upto(st, r.trial_id).await?;
    let complete = total == 0 || upto == Some(total - 1);
    if !complete {
        return Err(format!("trial {} ended with {total} samples but the server holds 0..={upto:?}; resend", r.trial_id));
    }
    let rows: Vec<(String,)> =
        sqlx::query_as("SELECT sample FROM telemetry WHERE trial_id = ? ORDER BY seq").bind(r.trial_id).fetch_all(&st.pool).await.map_err(|e| e.to_string())?;
    let records: Vec<TickRecord> = rows.iter().filter_map(|(t,)| serde_json::from_str(t).ok()).collect();
    let metrics = (!records.is_empty()).then(|| serde_json::to_string(&aros_agent::metrics::compute(&records, MOTOR_DT)).unwrap_or_default());
    let new_status = match (status.as_str(), r.state) {
        ("stopped", _) => "stopped",
        (_, TrialState::Completed) => "completed",
        (_, TrialState::Stopped) => "stopped",
        _ => "failed",
    };
    sqlx::query("UPDATE trials SET status = ?, metrics = ?, error = COALESCE(error, ?), finished_at = COALESCE(finished_at, ?) WHERE id = ?")
        .bind(new_status)
        .bind(metrics)
        .bind(r.reason.clone())
        .bind(now())
        .bind(r.trial_id)
        .execute(&st.pool)
        .await
        .map_err(|e| e.to_string())?;
    let _ = st.live.send(json!({"type": "trial", "trial_id": r.trial_id, "robot_id": robot_id, "status": new_status, "reason": r.reason}));
    // Acknowledge the end (even of an empty trial) so the agent can drop its spool.
    let _ = out.send(ServerMsg::Ack { trial_id: r.trial_id, upto: total.saturating_sub(1) });
    Ok(())
}
