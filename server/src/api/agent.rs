//! The agent link's endpoint (`/api/v1/agent`): a robot token's WebSocket
//! upgrade, handed to [`crate::link`] on the link runtime's workers.

use crate::api::extract::Robot;
use crate::link::{handle, MAX_MESSAGE, READ_BUFFER};
use crate::state::AppState;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::State;
use axum::response::Response;

#[utoipa::path(get, path = "/api/v1/agent", tag = "agent link", description = "WebSocket, robot token. Protocol v1, see `aros_agent::link`.", responses((status = 101, description = "Switching to WebSocket"), (status = 403, description = "Not a robot token", body = crate::error::ErrorBody)))]
pub async fn agent_ws(Robot(robot_id, credential): Robot, State(st): State<AppState>, ws: WebSocketUpgrade) -> Response {
    // The session runs on the sessions' workers, not on the API's (see `crate::http::runtime`).
    ws.max_message_size(MAX_MESSAGE).max_frame_size(MAX_MESSAGE).read_buffer_size(READ_BUFFER).on_upgrade(move |socket| async move {
        let sessions = st.link_runtime.clone();
        let _ = sessions.spawn(handle(st, robot_id, credential, socket)).await;
    })
}
