//! `/api/v1/foxglove`: a robot's live data in the Foxglove WebSocket
//! protocol (`foxglove.websocket.v1`, Foxglove's published specification),
//! so Foxglove (Open connection → Foxglove WebSocket) watches a trial as it
//! runs, with the same topics and types as the trial's MCAP export.
//!
//! **Channels** (one robot per connection, `?robot_id=N`), from the live
//! events every replica passes on ([`crate::store::replicas`]), so a robot
//! linked to another replica streams here too:
//!
//! | topic | encoding | type |
//! |---|---|---|
//! | `/aros/odometry` | cdr | `nav_msgs/msg/Odometry`: the estimate (every 25 Hz sample; an idle robot's at its status rate) |
//! | `/tf` | cdr | `tf2_msgs/msg/TFMessage`: `map` → `base_link` |
//! | `/cmd_vel` | cdr | `geometry_msgs/msg/Twist`: the command |
//! | `/aros/tracking_error` | cdr | `aros_msgs/msg/TrackingError`: Eq. (5)'s errors, v_r, ω_r, segment, solve time, fix |
//! | `/aros/location` | json | `foxglove.LocationFix`: the estimate in WGS 84, its σ from the EKF |
//! | `/aros/scene` | json | `foxglove.SceneUpdate`: the running trial's trees and path, at its first samples and to each new subscriber |
//! | `/aros/log` | json | `foxglove.Log`: trial state changes, e-stops, link changes |
//!
//! **Authentication.** A script sends `Authorization: Bearer <token>` on
//! the upgrade. A browser (Foxglove's app) cannot set a header, and a
//! long-lived secret does not belong in a URL, where proxies, histories
//! and logs keep it: so a signed-in user mints a ticket
//! (`POST /api/v1/foxglove/tickets`) and the URL carries only that, once,
//! within [`TICKET_TTL_S`]. The ticket is stored hashed, in the database, so
//! any replica takes it; taking it deletes it. The stream then runs on the
//! credential that minted it and ends within [`crate::api::live::TOKEN_CHECK`]
//! of its revocation, as the live socket does. The session cookie is not
//! accepted here (another site's page could open the socket with it).
//!
//! **A slow client** loses the oldest events, never the server's memory:
//! the stream reads the bounded live broadcast, and a client that falls
//! behind it skips what it missed (and is told so with a `status`).

use crate::api::extract::Viewer;
use crate::auth::{bearer_of, by_token, still_valid, Actor, Credential, Principal, Role};
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::live_event::{LiveEvent, LiveSample};
use crate::state::AppState;
use crate::store::db::now;
use crate::store::mcap_export::{self as mx, LOCATION_FIX_SCHEMA, LOG_SCHEMA, SCENE_UPDATE_SCHEMA};
use aros_agent::geometry::Pose;
use aros_agent::orchard::Orchard;
use aros_agent::ros2_msgs as msg;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{FromRequestParts, Query, State};
use axum::http::request::Parts;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::HashMap;
use tokio::sync::broadcast::error::RecvError;

/// The WebSocket subprotocol of the specification.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// How long a ticket may wait to be used [s].
pub const TICKET_TTL_S: f64 = 60.0;

/// `POST /api/v1/foxglove/tickets`: for which robot (to build the URL).
#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TicketRequest {
    #[serde(default)]
    pub robot_id: Option<i64>,
}

/// A single-use ticket for the Foxglove socket.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct FoxgloveTicket {
    pub ticket: String,
    /// When it stops being accepted [UNIX s].
    pub expires_at: f64,
    /// The socket's path with the ticket (and the robot, when given).
    pub url: String,
}

#[utoipa::path(post, path = "/api/v1/foxglove/tickets", tag = "live", request_body = TicketRequest,
    description = "Mints a single-use ticket for `/api/v1/foxglove`, valid for 60 s: the URL carries it instead of a token.",
    responses((status = 201, description = "The ticket", body = FoxgloveTicket), (status = 404, description = "No such robot", body = crate::error::ErrorBody)))]
pub async fn mint(Viewer(a): Viewer, State(st): State<AppState>, body: Option<ApiJson<TicketRequest>>) -> ApiResult<(StatusCode, ApiJson<FoxgloveTicket>)> {
    let req = body.map(|ApiJson(b)| b).unwrap_or_default();
    if let Some(id) = req.robot_id {
        crate::api::trials::robot_name(&st, id).await?;
    }
    let ticket = crate::auth::generate("fgt");
    let expires_at = now() + TICKET_TTL_S;
    let (kind, hash) = match &a.credential {
        Credential::Token(h) => ("token", h.clone()),
        Credential::Session(h) => ("session", h.clone()),
    };
    // Expired tickets go as new ones come.
    sqlx::query("DELETE FROM foxglove_tickets WHERE expires_at < $1").bind(now()).execute(&st.pool).await?;
    sqlx::query("INSERT INTO foxglove_tickets (hash, actor, role, credential_kind, credential_hash, expires_at) VALUES ($1, $2, $3, $4, $5, $6)")
        .bind(crate::auth::hash(&ticket))
        .bind(&a.name)
        .bind(a.role.as_str())
        .bind(kind)
        .bind(hash)
        .bind(expires_at)
        .execute(&st.pool)
        .await?;
    let url = match req.robot_id {
        Some(id) => format!("/api/v1/foxglove?robot_id={id}&ticket={ticket}"),
        None => format!("/api/v1/foxglove?ticket={ticket}"),
    };
    Ok((StatusCode::CREATED, ApiJson(FoxgloveTicket { ticket, expires_at, url })))
}

/// Takes a ticket: its actor, once, if it has not expired and its
/// credential still stands.
async fn take_ticket(st: &AppState, ticket: &str) -> ApiResult<Actor> {
    let row: Option<(String, String, String, String, f64)> =
        sqlx::query_as("DELETE FROM foxglove_tickets WHERE hash = $1 RETURNING actor, role, credential_kind, credential_hash, expires_at")
            .bind(crate::auth::hash(ticket))
            .fetch_optional(&st.pool)
            .await?;
    let refused = |why: &str| ApiError::Status(StatusCode::UNAUTHORIZED, format!("`ticket`: {why}; mint a new one (POST /api/v1/foxglove/tickets)"));
    let (name, role, kind, hash, expires_at) = row.ok_or_else(|| refused("not a ticket, or used already"))?;
    if expires_at < now() {
        return Err(refused("expired"));
    }
    let credential = if kind == "token" { Credential::Token(hash) } else { Credential::Session(hash) };
    if !still_valid(&st.pool, &credential).await? {
        return Err(refused("its credential was revoked or signed out"));
    }
    Ok(Actor { name, role: Role::parse(&role).unwrap_or(Role::Viewer), credential })
}

/// The socket's query.
#[derive(Debug, Deserialize)]
pub struct FoxgloveQuery {
    pub robot_id: Option<String>,
    pub ticket: Option<String>,
}

/// The upgrade's bearer token's actor, if it sent one (a wrong one is refused).
pub struct BearerAuth(Option<Actor>);

impl FromRequestParts<AppState> for BearerAuth {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, st: &AppState) -> Result<Self, ApiError> {
        let Some(token) = bearer_of(parts) else { return Ok(BearerAuth(None)) };
        match by_token(&st.pool, token.trim()).await? {
            Some(Principal::Person(a)) => Ok(BearerAuth(Some(a))),
            Some(Principal::Robot(..)) => Err(ApiError::Forbidden("robot tokens may only use the agent link".into())),
            None => Err(ApiError::Unauthorized),
        }
    }
}

#[utoipa::path(get, path = "/api/v1/foxglove", tag = "live", security(),
    params(("robot_id" = i64, Query, description = "The robot whose live data to stream"), ("ticket" = Option<String>, Query, description = "A single-use ticket from POST /api/v1/foxglove/tickets, for clients that cannot send `Authorization: Bearer`")),
    description = "A robot's live data in the Foxglove WebSocket protocol (subprotocol `foxglove.websocket.v1`): the estimate, transforms, command, tracking error, location, scene and log, with the MCAP export's topics and types.",
    responses((status = 101, description = "Switching to WebSocket"), (status = 400, description = "No `robot_id`, or the subprotocol not offered", body = crate::error::ErrorBody), (status = 401, description = "No credential, or a bad, used or expired ticket", body = crate::error::ErrorBody), (status = 404, description = "No such robot", body = crate::error::ErrorBody)))]
pub async fn foxglove_ws(
    BearerAuth(bearer): BearerAuth,
    State(st): State<AppState>,
    Query(q): Query<FoxgloveQuery>,
    ws: WebSocketUpgrade,
) -> ApiResult<Response> {
    let robot_id = match q.robot_id.as_deref() {
        None => return Err(ApiError::BadRequest("`robot_id`: which robot to stream (`/api/v1/foxglove?robot_id=N`)".into())),
        Some(r) => r.trim().parse::<i64>().map_err(|_| ApiError::BadRequest(format!("`robot_id`: `{}` is not a robot id", crate::error::clip(r))))?,
    };
    let actor = match (bearer, q.ticket.as_deref()) {
        (Some(a), _) => a,
        (None, Some(t)) => take_ticket(&st, t.trim()).await?,
        (None, None) => {
            return Err(ApiError::Status(
                StatusCode::UNAUTHORIZED,
                "not signed in: send `Authorization: Bearer <token>`, or mint a ticket (POST /api/v1/foxglove/tickets) and pass `?ticket=`".into(),
            ))
        }
    };
    let robot = crate::api::trials::robot_name(&st, robot_id).await?;
    // axum selects the subprotocol only if the client offered it.
    let ws = ws.protocols([SUBPROTOCOL]);
    if ws.selected_protocol().is_none() {
        return Err(ApiError::BadRequest(format!("the client must offer the WebSocket subprotocol `{SUBPROTOCOL}` (Sec-WebSocket-Protocol)")));
    }
    Ok(ws.max_message_size(64 << 10).on_upgrade(move |socket| stream(st, socket, actor, robot_id, robot)).into_response())
}

/// The channels every connection advertises, by id.
const CHANNELS: &[(u32, &str, Encoding)] = &[
    (1, "/aros/odometry", Encoding::Cdr("nav_msgs/msg/Odometry")),
    (2, "/tf", Encoding::Cdr("tf2_msgs/msg/TFMessage")),
    (3, "/cmd_vel", Encoding::Cdr("geometry_msgs/msg/Twist")),
    (4, "/aros/tracking_error", Encoding::Cdr("aros_msgs/msg/TrackingError")),
    (5, "/aros/location", Encoding::Json("foxglove.LocationFix", LOCATION_FIX_SCHEMA)),
    (6, "/aros/scene", Encoding::Json("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA)),
    (7, "/aros/log", Encoding::Json("foxglove.Log", LOG_SCHEMA)),
];

#[derive(Clone, Copy)]
enum Encoding {
    /// ROS 2 CDR under a `ros2msg` schema.
    Cdr(&'static str),
    /// JSON under a JSON schema: its name and schema.
    Json(&'static str, &'static str),
}

fn channel_id(topic: &str) -> u32 {
    CHANNELS.iter().find(|c| c.1 == topic).map(|c| c.0).expect("a channel of CHANNELS")
}

fn advertise() -> Value {
    let channels: Vec<Value> = CHANNELS
        .iter()
        .map(|(id, topic, enc)| match enc {
            Encoding::Cdr(ty) => json!({"id": id, "topic": topic, "encoding": "cdr", "schemaName": ty,
                                         "schema": aros_agent::ros2_schema::schema(ty).unwrap_or_default(), "schemaEncoding": "ros2msg"}),
            Encoding::Json(name, schema) => {
                json!({"id": id, "topic": topic, "encoding": "json", "schemaName": name, "schema": schema, "schemaEncoding": "jsonschema"})
            }
        })
        .collect();
    json!({"op": "advertise", "channels": channels})
}

/// What a client sends.
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

#[derive(Debug, Deserialize)]
struct Subscription {
    id: u32,
    #[serde(rename = "channelId")]
    channel_id: u32,
}

/// The trial this connection's robot runs: its start (for stamps), and its
/// orchard and path (for the scene and WGS 84).
struct RunningTrial {
    id: i64,
    started_at: f64,
    orchard: Option<Orchard>,
    path: Vec<(f64, f64)>,
}

/// One connection's state: subscriptions (subscription id by channel) and
/// the robot's running trial.
struct Session {
    robot_id: i64,
    subs: HashMap<u32, u32>,
    trial: Option<RunningTrial>,
    /// The frame for WGS 84: the running trial's orchard, else Simcoe's.
    frame: aros_agent::sensors::gnss::LocalFrame,
}

fn ns(unix: f64) -> u64 {
    (unix * 1e9).max(0.0) as u64
}

fn status(level: u8, message: &str) -> Message {
    Message::Text(json!({"op": "status", "level": level, "message": message}).to_string().into())
}

impl Session {
    /// The binary Message Data frame of `payload` on `channel`, if subscribed.
    fn frame(&self, topic: &str, at_ns: u64, payload: &[u8]) -> Option<Message> {
        let sub = *self.subs.get(&channel_id(topic))?;
        let mut b = Vec::with_capacity(13 + payload.len());
        b.push(0x01);
        b.extend_from_slice(&sub.to_le_bytes());
        b.extend_from_slice(&at_ns.to_le_bytes());
        b.extend_from_slice(payload);
        Some(Message::Binary(b.into()))
    }

    fn cdr<T: Serialize>(&self, topic: &str, at_ns: u64, m: &T) -> Option<Message> {
        if !self.subs.contains_key(&channel_id(topic)) {
            return None;
        }
        self.frame(topic, at_ns, &msg::to_cdr(m).ok()?)
    }

    fn json(&self, topic: &str, at_ns: u64, v: &Value) -> Option<Message> {
        self.frame(topic, at_ns, v.to_string().as_bytes())
    }

    /// The pose's messages: odometry, transform and location.
    fn pose(&self, at_ns: u64, p: &Pose, v: f64, omega: f64, sigma_xy: Option<f64>) -> Vec<Message> {
        let mut out = Vec::new();
        out.extend(self.cdr("/aros/odometry", at_ns, &mx::odometry(at_ns, p, v, omega)));
        out.extend(self.cdr("/tf", at_ns, &msg::TfMessage { transforms: vec![mx::transform(at_ns, "map", "base_link", p)] }));
        if self.subs.contains_key(&channel_id("/aros/location")) {
            if let Ok((lat, lon)) = self.frame.to_wgs84(p.x, p.y) {
                let var = sigma_xy.map(|s| s * s);
                let mut cov = [0.0; 9];
                if let Some(v) = var {
                    (cov[0], cov[4]) = (v, v);
                }
                out.extend(self.json("/aros/location", at_ns, &mx::location_fix(at_ns, "base_link", lat, lon, 0.0, &cov, if var.is_some() { 2 } else { 0 })));
            }
        }
        out
    }

    fn samples(&self, trial_id: i64, samples: &[LiveSample]) -> Vec<Message> {
        let start = self.trial.as_ref().filter(|t| t.id == trial_id).map(|t| t.started_at).unwrap_or_else(now);
        let mut out = Vec::new();
        for s in samples {
            let (Some(x), Some(y), Some(th)) = (s.x_est, s.y_est, s.theta_est) else { continue };
            let at = ns(start + s.t.unwrap_or(0.0));
            let (v, w) = (s.v_cmd.unwrap_or(0.0), s.omega_cmd.unwrap_or(0.0));
            out.extend(self.pose(at, &Pose::new(x, y, th), v, w, None));
            out.extend(self.cdr("/cmd_vel", at, &mx::twist(v, w)));
            let te = msg::TrackingError {
                header: mx::header(at, "base_link"),
                x_e: s.e_x.unwrap_or(f64::NAN),
                y_e: s.e_y.unwrap_or(f64::NAN),
                theta_e: s.e_theta.unwrap_or(f64::NAN),
                v_ref: s.v_ref.unwrap_or(f64::NAN),
                omega_ref: s.omega_ref.unwrap_or(f64::NAN),
                segment: mx::name(&s.segment),
                status: String::new(),
                solve_us: s.solve_us.unwrap_or(0.0),
                control_step: false,
                iterations: 0,
                fix: 0,
            };
            out.extend(self.cdr("/aros/tracking_error", at, &te));
        }
        out
    }

    fn log(&self, level: u8, message: String) -> Option<Message> {
        let at = ns(now());
        self.json("/aros/log", at, &mx::log(at, level, message))
    }

    fn scene(&self) -> Option<Message> {
        let t = self.trial.as_ref()?;
        let at = ns(now());
        self.json("/aros/scene", at, &mx::scene(at, t.orchard.as_ref(), &t.path))
    }
}

/// The robot's running trial, if any, with its orchard and path.
async fn running_trial(st: &AppState, robot_id: i64, trial_id: Option<i64>) -> Option<RunningTrial> {
    let row: Option<(i64, i64, Option<f64>, f64)> = match trial_id {
        Some(id) => sqlx::query_as("SELECT id, path_id, started_at, created_at FROM trials WHERE id = $1").bind(id).fetch_optional(&st.pool).await.ok()?,
        None => sqlx::query_as("SELECT id, path_id, started_at, created_at FROM trials WHERE robot_id = $1 AND status = 'running' ORDER BY id DESC LIMIT 1")
            .bind(robot_id)
            .fetch_optional(&st.pool)
            .await
            .ok()?,
    };
    let (id, path_id, started_at, created_at) = row?;
    let (orchard, path) = match crate::api::paths::load(st, path_id).await {
        Ok((_, oid, _, p)) => {
            let orchard = match oid {
                Some(o) => crate::api::orchards::load(st, o).await.ok(),
                None => None,
            };
            (orchard, p.samples.iter().step_by(12).map(|s| (s.x, s.y)).collect())
        }
        Err(_) => (None, Vec::new()),
    };
    Some(RunningTrial { id, started_at: started_at.unwrap_or(created_at), orchard, path })
}

async fn send_all(socket: &mut WebSocket, messages: Vec<Message>) -> Result<(), axum::Error> {
    for m in messages {
        socket.send(m).await?;
    }
    Ok(())
}

async fn stream(st: AppState, mut socket: WebSocket, actor: Actor, robot_id: i64, robot: String) {
    let mut rx = st.live.subscribe();
    let _ = st.replicas.watching().await;
    let mut session = Session { robot_id, subs: HashMap::new(), trial: None, frame: aros_agent::sensors::gnss::LocalFrame::simcoe() };
    session.set_trial(running_trial(&st, robot_id, None).await);
    let info = json!({"op": "serverInfo", "name": format!("aros-server {}", env!("CARGO_PKG_VERSION")), "capabilities": [],
                      "metadata": {"robot_id": robot_id.to_string(), "robot": robot}, "sessionId": format!("{}", ns(now()))});
    if socket.send(Message::Text(info.to_string().into())).await.is_err() || socket.send(Message::Text(advertise().to_string().into())).await.is_err() {
        return;
    }
    let mut check = tokio::time::interval(crate::api::live::TOKEN_CHECK);
    loop {
        let out: Vec<Message> = tokio::select! {
            _ = check.tick() => {
                if matches!(still_valid(&st.pool, &actor.credential).await, Ok(false)) {
                    let _ = socket.send(status(2, "the credential was revoked or signed out")).await;
                    return;
                }
                continue;
            }
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(text))) => session.on_client(&text),
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => vec![status(1, "binary client messages are not supported (no clientPublish)")],
            },
            ev = rx.recv() => match ev {
                Ok(ev) => {
                    // A trial's first samples: its scene, and the start in the log.
                    let mut started = Vec::new();
                    if let LiveEvent::Samples { trial_id, robot_id: r, .. } = &ev {
                        if *r == robot_id && session.trial.as_ref().is_none_or(|t| t.id != *trial_id) {
                            session.set_trial(running_trial(&st, robot_id, Some(*trial_id)).await);
                            started.extend(session.log(2, format!("trial {trial_id} is running")));
                            started.extend(session.scene());
                        }
                    }
                    started.extend(session.on_event(&ev));
                    started
                }
                Err(RecvError::Lagged(n)) => vec![status(1, &format!("this client fell behind: {n} live events were skipped"))],
                Err(RecvError::Closed) => return,
            },
        };
        if send_all(&mut socket, out).await.is_err() {
            return;
        }
    }
}

impl Session {
    fn set_trial(&mut self, t: Option<RunningTrial>) {
        if let Some(o) = t.as_ref().and_then(|t| t.orchard.as_ref()) {
            self.frame = o.frame();
        }
        self.trial = t;
    }

    fn on_client(&mut self, text: &str) -> Vec<Message> {
        match serde_json::from_str::<ClientOp>(text) {
            Ok(ClientOp::Subscribe { subscriptions }) => {
                let mut out = Vec::new();
                for s in subscriptions {
                    if !CHANNELS.iter().any(|c| c.0 == s.channel_id) {
                        out.push(status(1, &format!("subscribe: no channel {}", s.channel_id)));
                    } else if self.subs.values().any(|&id| id == s.id) {
                        out.push(status(1, &format!("subscribe: subscription id {} is in use", s.id)));
                    } else {
                        self.subs.insert(s.channel_id, s.id);
                        // A new subscriber to the scene gets the running trial's at once.
                        if s.channel_id == channel_id("/aros/scene") {
                            out.extend(self.scene());
                        }
                    }
                }
                out
            }
            Ok(ClientOp::Unsubscribe { subscription_ids }) => {
                self.subs.retain(|_, id| !subscription_ids.contains(id));
                Vec::new()
            }
            Err(e) => vec![status(1, &format!("not a message this server takes (subscribe, unsubscribe): {e}"))],
        }
    }

    fn on_event(&self, ev: &LiveEvent) -> Vec<Message> {
        let me = self.robot_id;
        match ev {
            LiveEvent::Samples { robot_id, trial_id, samples } if *robot_id == me => self.samples(*trial_id, samples),
            // An idle robot's pose, at its status rate.
            LiveEvent::Status { robot_id, live } if *robot_id == me && live.trial_id.is_none() => {
                let sigma = live.sensing.as_ref().map(|s| s.sigma_xy_m);
                self.pose(ns(now()), &Pose::new(live.x, live.y, live.theta), 0.0, 0.0, sigma)
            }
            LiveEvent::Trial { trial_id, robot_id: Some(r), status, reason } if *r == me => {
                let why = reason.as_ref().map(|r| format!(" ({r})")).unwrap_or_default();
                self.log(2, format!("trial {trial_id}: {}{why}", status.as_str())).into_iter().collect()
            }
            LiveEvent::Estop { robot_id, estop } if *robot_id == me => {
                self.log(if *estop { 4 } else { 2 }, if *estop { "e-stop pressed".into() } else { "e-stop released".into() }).into_iter().collect()
            }
            LiveEvent::Robot { robot_id, link, reason } if *robot_id == me => {
                self.log(3, format!("link {link:?}{}", reason.as_ref().map(|r| format!(": {r}")).unwrap_or_default())).into_iter().collect()
            }
            _ => Vec::new(),
        }
    }
}
