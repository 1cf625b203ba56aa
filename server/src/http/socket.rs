//! A link session's socket, writing half, shared by the session's outbox
//! (the link's outbox) and by safety commands: an e-stop is written on
//! it by the task that took the request, between two of the outbox's
//! frames, instead of waiting for the outbox to be scheduled among a flood
//! of sessions (see `docs/safety.md`).

use aros_agent::link::ServerMsg;
use axum::extract::ws::{Message, WebSocket};
use futures_util::stream::SplitSink;
use futures_util::SinkExt;
use std::time::Duration;

/// A session's socket, writing half: the outbox's, and the e-stop's.
pub type Sink = std::sync::Arc<tokio::sync::Mutex<SplitSink<WebSocket, Message>>>;

/// How long a safety frame written by [`write_now`] may take.
pub const URGENT_TIMEOUT: Duration = Duration::from_secs(2);

/// Writes `msg` on `sink` now, after the frame being written if any
/// (within [`URGENT_TIMEOUT`]); false if it could not be written.
pub async fn write_now(sink: &Sink, msg: &ServerMsg) -> bool {
    let Ok(text) = serde_json::to_string(msg) else { return false };
    let write = async { sink.lock().await.send(Message::Text(text.into())).await };
    matches!(tokio::time::timeout(URGENT_TIMEOUT, write).await, Ok(Ok(())))
}
