//! The server end of the agent link (`/api/v1/agent`, protocol v1, see
//! `aros_agent::link`): robot-token authentication, one session per robot,
//! telemetry stored exactly once per (trial, seq) by [`crate::store::ingest`]'s
//! group-commit writer and acknowledged once stored, trial
//! lifecycle from the agent's reports through [`crate::trials::lifecycle`], live
//! status for dashboards. Metrics of a finished robot trial are computed
//! here from the stored telemetry with the CLI's code, off the async workers.
//!
//! Every queue is bounded. Replies (acks, errors) wait for room in the
//! session's [`crate::link::outbox`], so an agent that sends without reading is
//! slowed by TCP, not buffered; a send that does not finish within
//! [`crate::link::outbox::SEND_TIMEOUT`], or a link silent for
//! [`IDLE_TIMEOUT`], closes the session. Error replies quote at most
//! [`crate::error::MAX_ECHO`] bytes of the input.

pub mod outbox;

use crate::auth::{still_valid, Credential};
use crate::error::clip;
use crate::link::outbox::{Outbox, SEND_TIMEOUT};
use crate::live_event::{LinkState, LiveEvent, LiveSample};
use crate::state::{AgentLink, AppState, CONTROL_QUEUE};
use crate::store::db::now;
use crate::trials::lifecycle::{Event, TrialStatus};
use aros_agent::link::{AgentMsg, Sample, ServerMsg, TrialReport, TrialState, FEATURE_ENDED, MAX_AGENT_MESSAGE, PROTOCOL_VERSION};
use aros_agent::trial::MOTOR_DT;
use axum::extract::ws::{Message, WebSocket};
use futures_util::StreamExt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::{mpsc, watch};

/// Largest agent message.
pub const MAX_MESSAGE: usize = MAX_AGENT_MESSAGE;
/// The session's WebSocket read buffer [bytes]. tungstenite zero-fills the
/// whole buffer before every read (128 KiB by default): at 1000 agents at
/// 25 Hz that is 3 GB/s of memset and 128 MiB of buffers. A 25 Hz batch is
/// about 500 bytes, a flood batch of 100 samples about 48 KiB (three reads).
pub const READ_BUFFER: usize = 16 << 10;
/// An agent sends a status every 250 ms; a link silent this long is dead.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(30);

/// Why a session ends when its robot's token is revoked.
pub const TOKEN_REVOKED: &str = "the robot's token was revoked";

static CONNECTION: AtomicU64 = AtomicU64::new(1);

/// The link's route.
pub const PATH: &str = aros_agent::link::PATH;

/// Why a session ended, for the close frame.
enum End {
    Quiet,
    Kicked(String),
    Refused(String),
}

/// Serves one agent's link on `socket` until it ends (the upgrade is
/// `crate::api::agent`'s).
pub async fn handle(st: AppState, robot_id: i64, credential: Credential, socket: WebSocket) {
    let (tx, mut rx) = socket.split();
    let sink: crate::http::socket::Sink = std::sync::Arc::new(tokio::sync::Mutex::new(tx));
    let (control, control_rx) = mpsc::channel::<ServerMsg>(CONTROL_QUEUE);
    let (kick, mut kicked) = watch::channel(None::<String>);
    let conn = CONNECTION.fetch_add(1, Ordering::Relaxed);
    let out = Outbox::start(st.clone(), robot_id, sink.clone(), control_rx);
    let session = AgentLink { conn, control, kick, sink };
    let mut peer = Peer { ended: false, unattached: Some(Unattached { session, credential }), status: StatusGate::default(), warned: Vec::new() };
    let end = loop {
        let next = tokio::select! {
            // A kick goes before any message that came with it.
            biased;
            _ = kicked.changed() => break End::Kicked(kicked.borrow().clone().unwrap_or_else(|| "the server closed the session".into())),
            n = tokio::time::timeout(IDLE_TIMEOUT, rx.next()) => n,
        };
        let text = match next {
            Err(_) => break End::Refused(format!("no message for {} s", IDLE_TIMEOUT.as_secs())),
            Ok(None) | Ok(Some(Err(_))) | Ok(Some(Ok(Message::Close(_)))) => break End::Quiet,
            Ok(Some(Ok(Message::Text(t)))) => t,
            Ok(Some(Ok(_))) => continue,
        };
        let outcome = match Incoming::parse(&text) {
            Ok(m) => on_message(&st, robot_id, m, &out, &mut peer).await,
            Err(e) => Err(Reply::Error(format!("cannot parse message: {e}"))),
        };
        match outcome {
            Ok(()) => {}
            Err(Reply::Error(e) | Reply::Storage(e)) => {
                // Waits for room: an agent that does not read is slowed, not buffered.
                if out.reply(ServerMsg::Error { message: clip(&e) }).await.is_err() {
                    break End::Quiet;
                }
            }
            Err(Reply::Closed) => break End::Quiet,
            Err(Reply::Close(e)) => break End::Refused(e),
        }
    };
    let reason = match end {
        End::Quiet => None,
        End::Kicked(r) | End::Refused(r) => Some(r),
    };
    // The batches already committed are acknowledged before the close.
    out.close(reason.clone(), SEND_TIMEOUT * 3).await;
    if st.detach(robot_id, conn).await {
        st.publish(LiveEvent::Robot { robot_id, link: LinkState::Offline, reason });
    }
}

/// What the server knows of the peer from its hello.
struct Peer {
    /// It understands `ended` (see `aros_agent::link::FEATURE_ENDED`).
    ended: bool,
    /// The session until it is attached: the robot is online, and takes
    /// commands, only once its hello has been reconciled (or its first
    /// other message arrived, from a peer that says no hello).
    unattached: Option<Unattached>,
    /// Which of its statuses are taken.
    status: StatusGate,
    /// The health thresholds its last status crossed.
    warned: Vec<aros_agent::health::HealthWarning>,
}

/// Statuses a robot's agent sends faster than this are dropped (an agent
/// sends 4 Hz), unless they change its e-stop, trial or fault, or carry a
/// trial report: a status flood then cannot crowd the e-stop events out of
/// the dashboards' streams, nor fill the link's writer.
pub const STATUS_MIN_INTERVAL: Duration = Duration::from_millis(100);

/// The most controllers and features of a hello's capabilities that are
/// kept (each clipped like every echoed text).
pub const MAX_CAPABILITY_ITEMS: usize = 32;

/// The per-robot throttle of statuses ([`STATUS_MIN_INTERVAL`]).
#[derive(Default)]
struct StatusGate {
    last: Option<(std::time::Instant, bool, Option<i64>, Option<String>)>,
}

impl StatusGate {
    /// Whether a status is taken at `now`.
    fn take(&mut self, live: &aros_agent::link::LiveStatus, report: bool, now: std::time::Instant) -> bool {
        let key = (live.estop, live.trial_id, live.fault.clone());
        let taken = match &self.last {
            None => true,
            Some((at, estop, trial, fault)) => report || now.duration_since(*at) >= STATUS_MIN_INTERVAL || (*estop, *trial, fault.clone()) != key,
        };
        if taken {
            self.last = Some((now, key.0, key.1, key.2));
        }
        taken
    }
}

/// A hello's capabilities with bounded size: at most
/// [`MAX_CAPABILITY_ITEMS`] controllers and features, every text clipped.
fn clip_capabilities(c: aros_agent::link::Capabilities) -> aros_agent::link::Capabilities {
    let few = |v: Vec<String>| v.iter().take(MAX_CAPABILITY_ITEMS).map(|s| clip(s)).collect();
    aros_agent::link::Capabilities { controllers: few(c.controllers), motors: clip(&c.motors), time_scale: c.time_scale, features: few(c.features) }
}

/// A session waiting for its hello.
struct Unattached {
    session: AgentLink,
    credential: Credential,
}

impl Peer {
    /// Makes this session the robot's one live link, once. A trial started
    /// before this is not on this link, so the hello's reconciliation may
    /// end it; one started after was sent here, after the reconciliation.
    async fn attach(&mut self, st: &AppState, robot_id: i64) {
        let Some(Unattached { session, credential }) = self.unattached.take() else { return };
        let kick = session.kick.clone();
        st.attach(robot_id, session).await;
        st.publish(LiveEvent::Robot { robot_id, link: LinkState::Online, reason: None });
        // A token revoked after the upgrade checked it but before the session
        // was attached found no session to kick: checked again once attached.
        if matches!(still_valid(&st.pool, &credential).await, Ok(false)) {
            let _ = kick.send(Some(TOKEN_REVOKED.into()));
        }
    }
}

/// What a message's failure asks of the session.
enum Reply {
    /// Tell the agent, keep the link.
    Error(String),
    /// The database failed, not the message: told as an error, or as a
    /// `retry` where the message was about a trial.
    Storage(String),
    /// Tell the agent and close the link (wrong protocol).
    Close(String),
    /// The socket is gone ([`crate::link::outbox::Closed`]): end the session.
    Closed,
}

impl From<crate::link::outbox::Closed> for Reply {
    fn from(_: crate::link::outbox::Closed) -> Self {
        Reply::Closed
    }
}

impl From<crate::store::telemetry::LoadError> for Reply {
    fn from(e: crate::store::telemetry::LoadError) -> Self {
        Reply::Storage(format!("storage unavailable: {e}"))
    }
}

impl From<sqlx::Error> for Reply {
    fn from(e: sqlx::Error) -> Self {
        Reply::Storage(format!("storage unavailable: {e}"))
    }
}

/// A trial as the link sees it.
struct TrialRow {
    status: TrialStatus,
    high_water: Option<i64>,
    sealed: bool,
}

async fn trial_of(st: &AppState, robot_id: i64, trial_id: i64) -> Result<TrialRow, Reply> {
    let row: Option<(Option<i64>, String, Option<i64>, i64)> =
        sqlx::query_as("SELECT t.robot_id, t.status, m.high_water, t.sealed FROM trials t LEFT JOIN trial_marks m ON m.trial_id = t.id WHERE t.id = $1")
            .bind(trial_id)
            .fetch_optional(&st.pool)
            .await?;
    match row {
        Some((Some(owner), status, high_water, sealed)) if owner == robot_id => Ok(TrialRow {
            status: TrialStatus::parse(&status).ok_or_else(|| Reply::Error(format!("trial {trial_id} has an unknown status `{status}`")))?,
            high_water,
            sealed: sealed != 0,
        }),
        _ => Err(Reply::Error(format!("trial {trial_id} is not a trial of this robot"))),
    }
}

/// An agent message as the session reads it: a telemetry batch, or any
/// other message.
enum Incoming {
    Telemetry { trial_id: i64, samples: Vec<Sample> },
    Other(Box<AgentMsg>),
}

/// A telemetry batch read straight into its fields (see [`Incoming::parse`]).
#[derive(serde::Deserialize)]
struct TelemetryFrame {
    #[serde(rename = "type")]
    _kind: TelemetryTag,
    trial_id: i64,
    samples: Vec<Sample>,
}

#[derive(serde::Deserialize)]
#[serde(rename_all = "snake_case")]
enum TelemetryTag {
    Telemetry,
}

impl Incoming {
    /// Parses one agent message. serde reads an internally tagged enum
    /// such as [`AgentMsg`] by buffering the whole message into a tree
    /// (its tag may come last) and then reading the tree: twice the work on
    /// the link's most frequent message. A telemetry batch whose tag comes
    /// first, as serde and so every `aros-agent` writes it, is read straight
    /// into its fields instead; anything else, and any message the fast
    /// path refuses, takes the general path, so the messages accepted and
    /// the errors reported are [`AgentMsg`]'s.
    fn parse(text: &str) -> Result<Self, serde_json::Error> {
        if text.starts_with(r#"{"type":"telemetry","#) {
            if let Ok(frame) = serde_json::from_str::<TelemetryFrame>(text) {
                return Ok(Incoming::Telemetry { trial_id: frame.trial_id, samples: frame.samples });
            }
        }
        serde_json::from_str::<AgentMsg>(text).map(|m| Incoming::Other(Box::new(m)))
    }
}

/// Sequence numbers are stored as SQL integers: at most `i64::MAX`.
fn checked_seq(s: &Sample) -> Result<i64, Reply> {
    i64::try_from(s.seq).map_err(|_| Reply::Error(format!("`seq` {} is over the largest sequence number {}", s.seq, i64::MAX)))
}

async fn on_message(st: &AppState, robot_id: i64, m: Incoming, out: &Outbox, peer: &mut Peer) -> Result<(), Reply> {
    if !matches!(&m, Incoming::Other(o) if matches!(**o, AgentMsg::Hello { .. })) {
        peer.attach(st, robot_id).await;
    }
    let m = match m {
        Incoming::Telemetry { trial_id, samples } => return on_telemetry(st, robot_id, trial_id, samples, out).await,
        Incoming::Other(m) => *m,
    };
    match m {
        AgentMsg::Hello { protocol, robot, capabilities, trials } => {
            if protocol != PROTOCOL_VERSION {
                return Err(Reply::Close(format!("protocol {protocol} is not supported; this server speaks {PROTOCOL_VERSION}")));
            }
            peer.ended = capabilities.features.iter().any(|f| f == FEATURE_ENDED);
            sqlx::query("UPDATE robots SET last_seen = $1 WHERE id = $2").bind(now()).bind(robot_id).execute(&st.pool).await?;
            let reconciled = match trials {
                Some(held) => reconcile(st, robot_id, &held).await,
                None => Ok(()),
            };
            peer.attach(st, robot_id).await;
            st.publish(LiveEvent::Hello { robot_id, robot: clip(&robot), capabilities: clip_capabilities(capabilities) });
            reconciled?;
            // A robot that reconnects while e-stopped gets the latch again
            // (read after attaching: a later e-stop reaches this session),
            // from memory first while its store is pending.
            if st.latches.pending_for(robot_id) {
                st.send_to(robot_id, ServerMsg::Estop);
            }
            let (estop,): (i64,) = sqlx::query_as("SELECT estop FROM robots WHERE id = $1").bind(robot_id).fetch_one(&st.pool).await?;
            if estop != 0 {
                st.send_to(robot_id, ServerMsg::Estop);
            }
        }
        AgentMsg::Telemetry { trial_id, samples } => on_telemetry(st, robot_id, trial_id, samples, out).await?,
        AgentMsg::Status { mut live, trial } => {
            live.fault = live.fault.as_deref().map(clip);
            if let Some(h) = live.health.as_mut() {
                h.warnings = aros_agent::health::warnings(h, &aros_agent::health::Thresholds::default());
            }
            let warnings = live.health.as_ref().map(|h| h.warnings.clone()).unwrap_or_default();
            if warnings != peer.warned {
                audit_health(st, robot_id, &peer.warned, &warnings).await;
                peer.warned = warnings;
            }
            st.statuses.lock().expect("statuses lock").insert(robot_id, live.clone());
            if !peer.status.take(&live, trial.is_some(), std::time::Instant::now()) {
                return Ok(());
            }
            let status = serde_json::to_string(&live).unwrap_or_default();
            st.ingest.status(robot_id, status).await.map_err(|e| Reply::Error(e.to_string()))?;
            st.publish(LiveEvent::Status { robot_id, live });
            if let Some(r) = trial {
                // The report is checked against what is stored: the
                // telemetry sent before it first.
                out.flush().await;
                let trial_id = r.trial_id;
                match on_report(st, robot_id, r, out, peer).await {
                    Err(Reply::Storage(message)) => {
                        out.reply(ServerMsg::Retry { trial_id, after_ms: crate::link::outbox::RETRY_AFTER_MS, message: clip(&message) }).await?;
                    }
                    other => other?,
                }
            }
        }
    }
    Ok(())
}

/// A telemetry batch, each sample as its row ([`crate::store::telemetry::row`]):
/// handed to the writer, which checks the trial (this robot's; sealed:
/// resends only) in its transaction; the ack (and the live samples) follow
/// the commit, in order, while the session reads on.
async fn on_telemetry(st: &AppState, robot_id: i64, trial_id: i64, samples: Vec<Sample>, out: &Outbox) -> Result<(), Reply> {
    let row = |s: &Sample| {
        let inputs = (!s.inputs.is_empty()).then(|| serde_json::to_vec(&s.inputs).unwrap_or_default());
        crate::store::telemetry::row::encode_with(&s.record, inputs.as_deref())
    };
    let rows = samples.iter().map(|s| Ok((checked_seq(s)?, s.record.t, row(s)))).collect::<Result<Vec<_>, Reply>>()?;
    let pending = st.ingest.submit(robot_id, trial_id, rows).await.map_err(|e| Reply::Error(e.to_string()))?;
    let live = (st.live.receiver_count() > 0 || st.replicas.watched()).then(|| samples.iter().map(|s| LiveSample::of(&s.record)).collect());
    out.push(trial_id, pending, live).await?;
    Ok(())
}

/// Audits the thresholds a robot's health newly crosses, and its return
/// within all of them.
async fn audit_health(st: &AppState, robot_id: i64, before: &[aros_agent::health::HealthWarning], now: &[aros_agent::health::HealthWarning]) {
    use crate::audit::{self, Action, Target};
    let who =
        crate::auth::Actor { name: format!("robot {robot_id}"), role: crate::auth::Role::Viewer, credential: crate::auth::Credential::Token(String::new()) };
    let new: Vec<&str> = now.iter().filter(|w| !before.contains(w)).map(|w| w.describe()).collect();
    if !new.is_empty() {
        tracing::warn!(robot_id, warnings = %new.join(", "), "robot health warning");
        audit::record(&st.pool, &who, Action::HealthWarning, Target::robot(robot_id).detail(new.join(", "))).await;
    }
    if now.is_empty() && !before.is_empty() {
        let was: Vec<&str> = before.iter().map(|w| w.describe()).collect();
        audit::record(&st.pool, &who, Action::HealthClear, Target::robot(robot_id).detail(format!("cleared: {}", was.join(", ")))).await;
    }
}

/// The agent says which trials it holds; the robot's other active trials
/// can never finish, so they end `interrupted`, with the reason.
async fn reconcile(st: &AppState, robot_id: i64, held: &[i64]) -> Result<(), Reply> {
    let active: Vec<(i64, String)> =
        sqlx::query_as("SELECT id, status FROM trials WHERE robot_id = $1 AND kind = 'robot' AND sealed = 0").bind(robot_id).fetch_all(&st.pool).await?;
    for (id, status) in active {
        if held.contains(&id) {
            continue;
        }
        let Some(from) = TrialStatus::parse(&status) else { continue };
        let reason = "the robot's agent reconnected without this trial (it restarted, or never received it)";
        // An operator-stopped trial keeps its status; it is only sealed.
        let to = if from == TrialStatus::Stopped { Ok(TrialStatus::Stopped) } else { from.apply(Event::Interrupt) };
        let Ok(to) = to else { continue };
        sqlx::query(
            "UPDATE trials SET status = $1, error = COALESCE(error, $2), sealed = 1, finished_at = COALESCE(finished_at, $3) WHERE id = $4 AND sealed = 0",
        )
        .bind(to.as_str())
        .bind(reason)
        .bind(now())
        .bind(id)
        .execute(&st.pool)
        .await?;
        st.publish(LiveEvent::Trial { trial_id: id, robot_id: Some(robot_id), status: to, reason: Some(reason.into()) });
    }
    Ok(())
}

async fn on_report(st: &AppState, robot_id: i64, r: TrialReport, out: &Outbox, peer: &Peer) -> Result<(), Reply> {
    let trial = trial_of(st, robot_id, r.trial_id).await?;
    if r.state == TrialState::Running {
        return Ok(());
    }
    let Some(total) = r.total_samples else {
        return Err(Reply::Error(format!("trial {}: an end report needs `total_samples`", r.trial_id)));
    };
    let total = i64::try_from(total).map_err(|_| Reply::Error(format!("`total_samples` {total} is over {}", i64::MAX)))?;
    let hw = trial.high_water.unwrap_or(-1);
    // Complete means exactly 0..total stored: nothing missing, nothing beyond.
    let beyond = crate::store::telemetry::rows::count(&mut *st.pool.acquire().await?, r.trial_id, total, i64::MAX).await?;
    if hw + 1 != total || beyond > 0 {
        return Err(Reply::Error(format!(
            "trial {} ended with {total} samples but the server holds 0..={hw}{}; resend",
            r.trial_id,
            if beyond > 0 { format!(" and {beyond} beyond") } else { String::new() }
        )));
    }
    if trial.sealed {
        // Already settled: acknowledge again so the agent drops its spool, change nothing.
        if total > 0 {
            out.reply(ServerMsg::Ack { trial_id: r.trial_id, upto: (total - 1) as u64 }).await?;
        }
        if peer.ended {
            out.reply(ServerMsg::Ended { trial_id: r.trial_id }).await?;
        }
        return Ok(());
    }
    let to = trial.status.apply(Event::Ended(r.state)).map_err(|e| Reply::Error(format!("trial {}: {e}", r.trial_id)))?;
    let metrics = trial_metrics(st, r.trial_id).await?;
    let reason = r.reason.as_deref().map(clip);
    let ended = sqlx::query(
        "UPDATE trials SET status = $1, metrics = $2, error = COALESCE(error, $3), sealed = 1, finished_at = COALESCE(finished_at, $4) WHERE id = $5 AND sealed = 0",
    )
    .bind(to.as_str())
    .bind(metrics)
    .bind(&reason)
    .bind(now())
    .bind(r.trial_id)
    .execute(&st.pool)
    .await?;
    if ended.rows_affected() == 1 {
        metrics::counter!(crate::monitoring::TRIALS_ENDED, "status" => to.as_str()).increment(1);
        if let Some(kind) = r.safety {
            metrics::counter!(crate::monitoring::SAFETY_STOPS, "kind" => kind.kind()).increment(1);
        }
    }
    st.compactor.wake();
    st.publish(LiveEvent::Trial { trial_id: r.trial_id, robot_id: Some(robot_id), status: to, reason });
    // Acknowledge the last sample again; an empty trial has none to claim
    // (its end is confirmed by `ended` alone).
    if total > 0 {
        out.reply(ServerMsg::Ack { trial_id: r.trial_id, upto: (total - 1) as u64 }).await?;
    }
    if peer.ended {
        out.reply(ServerMsg::Ended { trial_id: r.trial_id }).await?;
    }
    Ok(())
}

/// The paper's metrics of a trial's stored telemetry, decoded and computed
/// on the blocking pool; None without telemetry.
pub async fn trial_metrics(st: &AppState, trial_id: i64) -> Result<Option<String>, crate::store::telemetry::LoadError> {
    let records = crate::store::telemetry::records(&st.pool, trial_id).await?;
    let out = tokio::task::spawn_blocking(move || {
        (!records.is_empty()).then(|| serde_json::to_string(&aros_agent::metrics::compute(&records, MOTOR_DT)).unwrap_or_default())
    })
    .await;
    Ok(out.unwrap_or(None))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(t: f64) -> String {
        format!(
            r#"{{"t":{t},"estimate":{{"x":1.0,"y":0.5,"theta":0.1}},"reference":{{"t":{t},"x":1.1,"y":0.5,"theta":0.1,"v":0.5,"omega":0.0}},"command":{{"v":0.5,"omega":0.01}},"segment":"straight","fix":4,"control_step":true,"status":"ok","solve_us":12.0,"iterations":2}}"#
        )
    }

    fn samples() -> String {
        format!(r#"[{{"seq":0,"record":{}}},{{"seq":1,"record":{}}}]"#, record(0.0), record(0.04))
    }

    #[test]
    fn the_fast_path_reads_a_batch_as_the_general_path_does() {
        let tag_first = format!(r#"{{"type":"telemetry","trial_id":7,"samples":{}}}"#, samples());
        let tag_last = format!(r#"{{"trial_id":7,"samples":{},"type":"telemetry"}}"#, samples());
        let Ok(Incoming::Telemetry { trial_id, samples: fast }) = Incoming::parse(&tag_first) else { panic!("the tag-first batch takes the fast path") };
        let Ok(Incoming::Other(general)) = Incoming::parse(&tag_last) else { panic!("the tag-last batch takes the general path") };
        let AgentMsg::Telemetry { trial_id: general_id, samples: general } = *general else { panic!("the tag-last batch takes the general path") };
        assert_eq!(trial_id, general_id);
        assert_eq!(fast, general);
        for (s, t) in fast.iter().zip([0.0, 0.04]) {
            assert_eq!(s.record, serde_json::from_str::<aros_agent::record::TickRecord>(&record(t)).unwrap());
        }
    }

    #[test]
    fn a_batch_the_fast_path_refuses_gets_the_general_paths_error() {
        let bad = [
            // A record without its time.
            format!(r#"{{"type":"telemetry","trial_id":7,"samples":[{{"seq":0,"record":{}}}]}}"#, record(0.0).replacen(r#""t":0,"#, "", 1)),
            // A negative sequence number.
            format!(r#"{{"type":"telemetry","trial_id":7,"samples":[{{"seq":-1,"record":{}}}]}}"#, record(0.0)),
            // Two tags.
            r#"{"type":"telemetry","trial_id":7,"samples":[],"type":"status"}"#.to_string(),
            // Not JSON.
            r#"{"type":"telemetry","trial_id":7,"samples":["#.to_string(),
        ];
        for text in bad {
            let general = serde_json::from_str::<AgentMsg>(&text).expect_err(&text).to_string();
            assert_eq!(Incoming::parse(&text).err().map(|e| e.to_string()), Some(general), "{text}");
        }
    }
}
