//! The agent's link to the server: connect, say hello (with the trials it
//! holds), stream the spool, obey commands; on any failure wait and
//! reconnect, 1 s doubling to 10 s, back to 1 s after a session that stayed
//! up [`HEALTHY_SESSION`]. An `error` from the server is logged, not fatal;
//! the server closes the link itself when it means to. The onboard loop
//! never waits for the link.

use crate::agent::health::HealthProbe;
use crate::agent::onboard::{self, Command, Onboard};
use crate::agent::robot::Robot;
use crate::agent::spool::Spool;
use crate::agent::tls::{LinkSecurity, Transport};
use crate::control::ControllerKind;
use crate::geometry::Twist;
use crate::link::{AgentMsg, Capabilities, ServerMsg, FEATURE_ENDED, MAX_SERVER_MESSAGE, PROTOCOL_VERSION};
use crate::trial::TrialConfig;
use futures_util::{SinkExt, StreamExt};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Notify;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::Message;

#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// Server base URL, e.g. `http://127.0.0.1:8080`.
    pub server: String,
    pub token: String,
    pub name: String,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// Spool directory (None: memory only).
    pub spool_dir: Option<PathBuf>,
    /// Resume a trial the agent was running when it stopped (simulated
    /// robots only: their world replays deterministically); otherwise such
    /// a trial ends `interrupted`.
    pub resume: bool,
    /// The robot it drives.
    pub robot: Robot,
    /// TLS and cleartext choices for the link ([`crate::agent::tls`]).
    pub security: LinkSecurity,
}

/// A session that stayed up this long resets the reconnect backoff.
pub const HEALTHY_SESSION: Duration = Duration::from_secs(5);

fn ws_url(base: &str) -> String {
    let b = base.trim_end_matches('/');
    let b = b
        .strip_prefix("http://")
        .map(|r| format!("ws://{r}"))
        .or_else(|| b.strip_prefix("https://").map(|r| format!("wss://{r}")))
        .unwrap_or_else(|| b.to_string());
    format!("{b}{}", crate::link::PATH)
}

/// Runs the agent until `shutdown` is notified.
pub async fn run_agent(cfg: AgentConfig, shutdown: Arc<Notify>) -> Result<(), AgentError> {
    let transport = crate::agent::tls::cleartext(&cfg.server, cfg.security.allow_insecure)?;
    let tls = match transport {
        Transport::Tls => Some(cfg.security.client_config()?),
        Transport::Loopback | Transport::Insecure => None,
    };
    let link = Link { cfg: &cfg, transport, tls };
    let mut probe = HealthProbe::new(cfg.spool_dir.clone(), cfg.robot.battery_source(cfg.time_scale));
    let spool = Arc::new(Mutex::new(Spool::open(cfg.spool_dir.clone(), 2_000_000).map_err(AgentError::Spool)?));
    let wake = Arc::new(Notify::new());
    let w = wake.clone();
    let onboard = onboard::spawn(spool.clone(), cfg.robot.clone(), cfg.time_scale, cfg.resume, Arc::new(move || w.notify_one()));
    let mut backoff = Duration::from_secs(1);
    loop {
        let began = tokio::time::Instant::now();
        let mut connected = false;
        tokio::select! {
            _ = shutdown.notified() => return Ok(()),
            e = session(&link, &onboard, &wake, &mut probe, &mut connected) => {
                if connected && began.elapsed() >= HEALTHY_SESSION {
                    backoff = Duration::from_secs(1);
                }
                // No driver can reach the robot without the link: its drive ends now.
                let _ = onboard.tx.send(Command::TeleopEnd);
                tracing::warn!(robot = %cfg.name, error = %e, retry_in_s = backoff.as_secs_f64(), "link down; retrying");
            }
        }
        tokio::select! {
            _ = shutdown.notified() => return Ok(()),
            _ = tokio::time::sleep(backoff) => {}
        }
        backoff = (backoff * 2).min(Duration::from_secs(10));
    }
}

/// Why the agent could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("cannot open spool: {0}")]
    Spool(std::io::Error),
    #[error("{0}")]
    Cleartext(#[from] crate::agent::tls::CleartextError),
    #[error("TLS: {0}")]
    Tls(#[from] crate::agent::tls::TlsSetupError),
}

/// What every connection of a run shares: the configuration, how the URL
/// carries the token, and the TLS configuration for `https://`.
struct Link<'a> {
    cfg: &'a AgentConfig,
    transport: Transport,
    tls: Option<Arc<rustls::ClientConfig>>,
}

/// Why a connection to the server ended; the agent retries after it.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("bad server URL {server}: {reason}")]
    Url { server: String, reason: String },
    #[error("token is not a valid header value")]
    Token,
    #[error("cannot connect to {server}: {reason}")]
    Connect { server: String, reason: String },
    /// The server's certificate did not verify (or the handshake failed).
    #[error("TLS with {host} failed: {reason}")]
    Certificate { host: String, reason: String },
    /// The server closed the link (with its reason, `: …`, when it gave one).
    #[error("server closed the link{0}")]
    Closed(String),
    #[error("link error: {0}")]
    Socket(String),
    #[error("send failed: {0}")]
    Send(String),
}

/// One connection, until it fails; returns why. Sets `connected` once the
/// server took the hello.
async fn session(link: &Link<'_>, onboard: &Onboard, wake: &Notify, probe: &mut HealthProbe, connected: &mut bool) -> LinkError {
    match session_inner(link, onboard, wake, probe, connected).await {
        Ok(never) => match never {},
        Err(e) => e,
    }
}

/// How often the link's round trip is measured.
pub const PING_PERIOD: Duration = Duration::from_secs(1);

/// The link's socket sends each message at once (`disable_nagle`).
pub const NO_DELAY: bool = true;

async fn session_inner(
    link: &Link<'_>,
    onboard: &Onboard,
    wake: &Notify,
    probe: &mut HealthProbe,
    connected: &mut bool,
) -> Result<std::convert::Infallible, LinkError> {
    let cfg = link.cfg;
    let mut req = ws_url(&cfg.server).into_client_request().map_err(|e| LinkError::Url { server: cfg.server.clone(), reason: e.to_string() })?;
    req.headers_mut().insert("Authorization", format!("Bearer {}", cfg.token).parse().map_err(|_| LinkError::Token)?);
    let host = req.uri().host().unwrap_or_default().to_string();
    if link.transport == Transport::Insecure {
        tracing::warn!(robot = %cfg.name, server = %cfg.server, "sending the robot token in cleartext (--allow-insecure)");
    }
    let limits = WebSocketConfig::default().max_message_size(Some(MAX_SERVER_MESSAGE)).max_frame_size(Some(MAX_SERVER_MESSAGE));
    let connector = link.tls.clone().map(tokio_tungstenite::Connector::Rustls);
    // Nagle off (TCP_NODELAY), as the server's side is: with it on, a
    // sample that follows a live status within the server's delayed ACK
    // (40 ms on Linux) waited for that ACK, and about 1 % of the ingest
    // benchmark's acks took 40 ms more (docs/ingest.md).
    let (ws, _) = tokio_tungstenite::connect_async_tls_with_config(req, Some(limits), NO_DELAY, connector).await.map_err(|e| match e {
        tokio_tungstenite::tungstenite::Error::Tls(t) => LinkError::Certificate { host, reason: t.to_string() },
        tokio_tungstenite::tungstenite::Error::Io(io) if io.get_ref().is_some_and(|inner| inner.is::<rustls::Error>()) => {
            LinkError::Certificate { host, reason: io.to_string() }
        }
        e => LinkError::Connect { server: cfg.server.clone(), reason: e.to_string() },
    })?;
    let (mut tx, mut rx) = ws.split();
    let hello = AgentMsg::Hello {
        protocol: PROTOCOL_VERSION,
        robot: cfg.name.clone(),
        capabilities: Capabilities {
            controllers: ControllerKind::ALL.iter().map(|k| k.name().to_string()).collect(),
            motors: cfg.robot.kind().into(),
            time_scale: cfg.time_scale,
            features: vec![FEATURE_ENDED.to_string()],
        },
        trials: Some(onboard.held()),
    };
    send(&mut tx, &hello).await?;
    *connected = true;
    onboard.spool.lock().expect("spool lock").rewind();
    let mut status_tick = tokio::time::interval(Duration::from_millis(250));
    // The link's round trip: a ping every PING_PERIOD carrying when it left.
    let mut ping_tick = tokio::time::interval(PING_PERIOD);
    let epoch = std::time::Instant::now();
    let mut rtt: Option<Duration> = None;
    // Trials the server asked to be sent again ([`ServerMsg::Retry`]), and when.
    let mut retry: std::collections::BTreeMap<i64, tokio::time::Instant> = Default::default();
    loop {
        // Drain the spool: telemetry first, then end-of-trial reports.
        loop {
            let batches = onboard.spool.lock().expect("spool lock").next_batches(500);
            if batches.is_empty() {
                break;
            }
            for (trial_id, samples) in batches {
                send(&mut tx, &AgentMsg::Telemetry { trial_id, samples }).await?;
            }
        }
        let reports = onboard.spool.lock().expect("spool lock").reports_to_send();
        for r in reports {
            let live = onboard.live.lock().expect("live lock").clone();
            send(&mut tx, &AgentMsg::Status { live, trial: Some(r) }).await?;
        }
        let next_retry = retry.values().min().copied();
        tokio::select! {
            _ = wake.notified() => {}
            _ = tokio::time::sleep_until(next_retry.unwrap_or_else(|| tokio::time::Instant::now() + Duration::from_secs(3600))), if next_retry.is_some() => {
                let now = tokio::time::Instant::now();
                let due: Vec<i64> = retry.iter().filter(|(_, at)| **at <= now).map(|(id, _)| *id).collect();
                let mut spool = onboard.spool.lock().expect("spool lock");
                for id in due {
                    retry.remove(&id);
                    spool.rewind_trial(id);
                }
            }
            _ = status_tick.tick() => {
                let mut live = onboard.live.lock().expect("live lock").clone();
                let waiting = onboard.spool.lock().expect("spool lock").pending();
                let command = if live.trial_id.is_some() { live.command } else { [0.0; 2] };
                live.health = Some(Box::new(probe.sample(waiting, command, rtt)));
                send(&mut tx, &AgentMsg::Status { live, trial: None }).await?;
            }
            _ = ping_tick.tick() => {
                let sent = (epoch.elapsed().as_nanos() as u64).to_be_bytes();
                tx.send(Message::Ping(sent.to_vec().into())).await.map_err(|e| LinkError::Send(e.to_string()))?;
            }
            msg = rx.next() => {
                let msg = match msg {
                    None => return Err(LinkError::Closed(String::new())),
                    Some(Err(e)) => return Err(LinkError::Socket(e.to_string())),
                    Some(Ok(m)) => m,
                };
                let text = match msg {
                    Message::Text(t) => t.to_string(),
                    Message::Close(f) => return Err(LinkError::Closed(f.map(|f| format!(": {}", f.reason)).unwrap_or_default())),
                    Message::Pong(p) => {
                        if let Ok(sent) = <[u8; 8]>::try_from(p.as_ref()) {
                            rtt = epoch.elapsed().checked_sub(Duration::from_nanos(u64::from_be_bytes(sent)));
                        }
                        continue;
                    }
                    _ => continue,
                };
                match serde_json::from_str::<ServerMsg>(&text) {
                    Ok(ServerMsg::Ack { trial_id, upto }) => {
                        let _ = onboard.spool.lock().expect("spool lock").ack(trial_id, upto);
                    }
                    Ok(ServerMsg::StartTrial { trial_id, path, controller, seed, terrain, plant, orchard }) => {
                        tracing::info!(robot = %cfg.name, trial_id, controller = controller.kind().name(), "trial started by the server");
                        let mut cfg = TrialConfig { controller: *controller, seed, terrain, plant, ..Default::default() };
                        if let Some(o) = orchard {
                            cfg.orchard = *o;
                        }
                        let _ = onboard.tx.send(Command::Start { trial_id, cfg: Box::new(cfg), path: Arc::new(*path) });
                    }
                    Ok(ServerMsg::Stop { trial_id }) => {
                        tracing::info!(robot = %cfg.name, trial_id, "stop asked by the server");
                        let _ = onboard.tx.send(Command::Stop(trial_id));
                    }
                    Ok(ServerMsg::Ended { trial_id }) => onboard.spool.lock().expect("spool lock").finish(trial_id),
                    Ok(ServerMsg::Estop) => {
                        tracing::warn!(robot = %cfg.name, "e-stop latched by the server");
                        let _ = onboard.tx.send(Command::Estop);
                    }
                    Ok(ServerMsg::Release) => {
                        tracing::info!(robot = %cfg.name, "e-stop released by the server");
                        let _ = onboard.tx.send(Command::Release);
                    }
                    Ok(ServerMsg::Teleop { v, omega, max_v, max_omega }) => {
                        let _ = onboard.tx.send(Command::Teleop { cmd: Twist::new(v, omega), max: Twist::new(max_v, max_omega) });
                    }
                    Ok(ServerMsg::TeleopEnd) => {
                        tracing::info!(robot = %cfg.name, "teleoperation ended by the server");
                        let _ = onboard.tx.send(Command::TeleopEnd);
                    }
                    Ok(ServerMsg::Retry { trial_id, after_ms, message }) => {
                        // The first of a run of refusals sets the time; the
                        // rest (the batches in flight behind it) keep it.
                        if !retry.contains_key(&trial_id) {
                            tracing::warn!(robot = %cfg.name, trial_id, after_ms, reason = %message, "trial not stored; sending it again");
                        }
                        let after = Duration::from_millis(after_ms.clamp(50, 60_000));
                        retry.entry(trial_id).or_insert_with(|| tokio::time::Instant::now() + after);
                    }
                    Ok(ServerMsg::Error { message }) => tracing::warn!(robot = %cfg.name, message = %message, "the server refused a message"),
                    Err(e) => tracing::warn!(robot = %cfg.name, error = %e, "ignoring a message the agent does not understand"),
                }
            }
        }
    }
}

async fn send<S>(tx: &mut S, msg: &AgentMsg) -> Result<(), LinkError>
where
    S: futures_util::Sink<Message> + Unpin,
    S::Error: std::fmt::Display,
{
    let text = serde_json::to_string(msg).map_err(|e| LinkError::Send(e.to_string()))?;
    tx.send(Message::Text(text.into())).await.map_err(|e| LinkError::Send(e.to_string()))
}
