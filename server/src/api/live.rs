//! `/api/v1/live`: a WebSocket for dashboards (operator token, as a Bearer
//! header or `?token=`). It pushes robot link changes, live status (pose,
//! fix, tracking error, command, solver time, progress), e-stops and trial
//! state changes as JSON events. A slow client skips events rather than
//! slowing the service. The stream ends within [`TOKEN_CHECK`] of its token
//! being revoked.

use crate::auth::{still_valid, OperatorSession};
use crate::state::AppState;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use tokio::sync::broadcast::error::RecvError;

#[utoipa::path(get, path = "/api/v1/live", tag = "live", description = "WebSocket for dashboards (operator token, header or `?token=`): robot status, poses, trial progress.", params(("token" = Option<String>, Query, description = "Operator token")), responses((status = 101, description = "Switching to WebSocket")))]
pub async fn live_ws(session: OperatorSession, State(st): State<AppState>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(64 << 10).on_upgrade(move |socket| stream(st, socket, session.token_hash))
}

/// How often a live stream checks that its token is still valid.
pub const TOKEN_CHECK: std::time::Duration = std::time::Duration::from_secs(5);

async fn stream(st: AppState, mut socket: WebSocket, token_hash: String) {
    let mut rx = st.live.subscribe();
    let mut check = tokio::time::interval(TOKEN_CHECK);
    loop {
        tokio::select! {
            _ = check.tick() => {
                if matches!(still_valid(&st.pool, &token_hash).await, Ok(false)) {
                    let frame = axum::extract::ws::CloseFrame { code: 4001, reason: "the token was revoked".into() };
                    let _ = socket.send(Message::Close(Some(frame))).await;
                    return;
                }
            }
            ev = rx.recv() => match ev {
                Ok(v) => {
                    if socket.send(Message::Text(v.to_string().into())).await.is_err() {
                        return;
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    let _ = socket.send(Message::Text(serde_json::json!({"type": "lagged", "skipped": n}).to_string().into())).await;
                }
                Err(RecvError::Closed) => return,
            },
            msg = socket.recv() => match msg {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                _ => {}
            },
        }
    }
}
