//! `/api/v1/live`: a WebSocket for dashboards. It pushes robot link
//! changes, live status (pose, fix, tracking error, command, solver time,
//! progress), e-stops and trial state changes as JSON events.
//!
//! It authenticates like the REST API, by the session cookie (a browser
//! sends it on the upgrade) or an `Authorization: Bearer` header, and never
//! by a token in the URL. A client that can set neither opens the socket
//! and sends `{"type": "auth", "token": "…"}` as its first message within
//! [`AUTH_WAIT`]; anything else closes it with code 4001. A slow client
//! skips events rather than slowing the service. The stream ends within
//! [`TOKEN_CHECK`] of its credential being revoked or signed out. An
//! upgrade that sends an `Origin` other than this service's is refused
//! ([`crate::http::csrf`]).
//!
//! A dashboard drives a robot whose lease its operator holds by sending
//! `{"type": "teleop", "robot_id": ID, "v": V, "omega": W}` (m/s, rad/s) at
//! 20 Hz ([`crate::api::teleop`]); a refused or malformed message is
//! answered, to this dashboard alone, by a `refused` event naming why.
//! When the socket closes, the leases it drove end and their robots stop.

use crate::api::extract::principal;
use crate::auth::{by_token, still_valid, Actor, Credential, Principal};
use crate::live_event::LiveEvent;
use crate::state::AppState;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{FromRequestParts, State};
use axum::http::request::Parts;
use axum::response::Response;
use serde::Deserialize;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;

/// The upgrade request's credential, if it had one.
pub struct LiveAuth(Option<Actor>);

impl FromRequestParts<AppState> for LiveAuth {
    type Rejection = crate::error::ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Self::Rejection> {
        // A browser always sends `Origin` on a WebSocket upgrade: only the
        // dashboard's own may open a stream with its cookie.
        crate::http::csrf::origin_allowed(&parts.headers, false)?;
        match principal(state, parts).await {
            Ok(Principal::Person(a)) => Ok(LiveAuth(Some(a))),
            Ok(Principal::Robot(..)) => Err(crate::error::ApiError::Forbidden("robot tokens may only use the agent link".into())),
            // No credential, or a stale cookie: the first message may still
            // authenticate. A wrong bearer token is refused at once.
            Err(crate::error::ApiError::Unauthorized) if !parts.headers.contains_key(axum::http::header::AUTHORIZATION) => Ok(LiveAuth(None)),
            Err(e) => Err(e),
        }
    }
}

#[utoipa::path(get, path = "/api/v1/live", tag = "live", security(),
    description = "WebSocket for dashboards: robot status, poses, trial progress. Authenticates by the session cookie, an `Authorization: Bearer` header, or a first message `{\"type\": \"auth\", \"token\": \"…\"}`. Every message it sends is a `LiveEvent` (components), tagged by `type`.",
    responses((status = 101, description = "Switching to WebSocket")))]
pub async fn live_ws(LiveAuth(actor): LiveAuth, State(st): State<AppState>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(64 << 10).on_upgrade(move |socket| stream(st, socket, actor))
}

/// How often a live stream checks that its credential is still valid.
pub const TOKEN_CHECK: Duration = Duration::from_secs(5);
/// How long an unauthenticated socket has to send its `auth` message.
pub const AUTH_WAIT: Duration = Duration::from_secs(5);
/// Close code for a refused or revoked credential.
const CLOSE_AUTH: u16 = 4001;

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
enum FirstMessage {
    Auth { token: String },
}

/// What a dashboard may send once authenticated.
#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
enum ClientMessage {
    /// A driver's twist for a robot it holds the lease of.
    Teleop { robot_id: i64, v: f64, omega: f64 },
}

async fn close(mut socket: WebSocket, reason: &'static str) {
    let _ = socket.send(Message::Close(Some(CloseFrame { code: CLOSE_AUTH, reason: reason.into() }))).await;
}

/// The actor of a first `auth` message.
async fn first_message(st: &AppState, socket: &mut WebSocket) -> Option<Actor> {
    let msg = tokio::time::timeout(AUTH_WAIT, socket.recv()).await.ok()??.ok()?;
    let Message::Text(text) = msg else { return None };
    let FirstMessage::Auth { token } = serde_json::from_str(&text).ok()?;
    match by_token(&st.pool, token.trim()).await.ok()?? {
        Principal::Person(a) => Some(a),
        Principal::Robot(..) => None,
    }
}

async fn send(socket: &mut WebSocket, event: &LiveEvent) -> Result<(), axum::Error> {
    let text = serde_json::to_string(event).unwrap_or_default();
    socket.send(Message::Text(text.into())).await
}

async fn stream(st: AppState, mut socket: WebSocket, actor: Option<Actor>) {
    let actor = match actor {
        Some(a) => a,
        None => match first_message(&st, &mut socket).await {
            Some(a) => a,
            None => return close(socket, "not authenticated: send {\"type\": \"auth\", \"token\": …} first, or sign in").await,
        },
    };
    let credential: Credential = actor.credential.clone();
    let mut rx = st.live.subscribe();
    // Other replicas publish their events while dashboards watch here.
    let _ = st.replicas.watching().await;
    let mut check = tokio::time::interval(TOKEN_CHECK);
    let mut driving = crate::api::teleop::Driving::default();
    let ended = drive_and_watch(&st, &mut socket, &actor, &credential, &mut rx, &mut check, &mut driving).await;
    driving.close(&st, &actor).await;
    if let Some(reason) = ended {
        close(socket, reason).await;
    }
}

/// The stream's loop; returns the reason to close with, if it is closed
/// for its credential.
async fn drive_and_watch(
    st: &AppState,
    socket: &mut WebSocket,
    actor: &Actor,
    credential: &Credential,
    rx: &mut tokio::sync::broadcast::Receiver<LiveEvent>,
    check: &mut tokio::time::Interval,
    driving: &mut crate::api::teleop::Driving,
) -> Option<&'static str> {
    loop {
        tokio::select! {
            _ = check.tick() => {
                if matches!(still_valid(&st.pool, credential).await, Ok(false)) {
                    return Some("the credential was revoked or signed out");
                }
            }
            ev = rx.recv() => match ev {
                Ok(event) => {
                    if send(socket, &event).await.is_err() {
                        return None;
                    }
                }
                Err(RecvError::Lagged(skipped)) => {
                    let _ = send(socket, &LiveEvent::Lagged { skipped }).await;
                }
                Err(RecvError::Closed) => return None,
            },
            msg = socket.recv() => match msg {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return None,
                Some(Ok(Message::Text(text))) => {
                    let answer = match serde_json::from_str::<ClientMessage>(&text) {
                        Ok(ClientMessage::Teleop { robot_id, v, omega }) => driving.command(st, actor, robot_id, v, omega).await,
                        Err(e) => Some(LiveEvent::Refused { robot_id: None, message: format!("not a message this socket takes ({e}); it takes {{\"type\": \"teleop\", \"robot_id\", \"v\", \"omega\"}}") }),
                    };
                    if let Some(a) = answer {
                        if send(socket, &a).await.is_err() {
                            return None;
                        }
                    }
                }
                _ => {}
            },
        }
    }
}
