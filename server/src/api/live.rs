//! `/api/v1/live`: a WebSocket for dashboards (operator token, as a Bearer
//! header or `?token=`). It pushes robot link changes, live status (pose,
//! fix, tracking error, command, solver time, progress), e-stops and trial
//! state changes as JSON events. A slow client skips events rather than
//! slowing the service.

use crate::auth::Operator;
use crate::state::AppState;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use tokio::sync::broadcast::error::RecvError;

#[utoipa::path(get, path = "/api/v1/live", tag = "live", description = "WebSocket for dashboards (operator token, header or `?token=`): robot status, poses, trial progress.", params(("token" = Option<String>, Query, description = "Operator token")), responses((status = 101, description = "Switching to WebSocket")))]
pub async fn live_ws(_: Operator, State(st): State<AppState>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(64 << 10).on_upgrade(move |socket| stream(st, socket))
}

async fn stream(st: AppState, mut socket: WebSocket) {
    let mut rx = st.live.subscribe();
    loop {
        tokio::select! {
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
