//! Replicas: several `aros-server` processes on one PostgreSQL database,
//! behind a reverse proxy (docs/deploy.md).
//!
//! An agent holds its link with one replica; an operator's request may
//! land on any. Three things cross replicas, all through PostgreSQL:
//!
//! * **Presence**: each replica keeps a row per robot it holds a session
//!   of in `agent_presence`, renewed every [`HEARTBEAT`]; a row older than
//!   [`PRESENCE_TTL`] (a replica that died) counts as offline.
//! * **Commands** to an agent held elsewhere (start, stop, e-stop, release,
//!   close the session): a row in `agent_commands` addressed to the holding
//!   replica and a `NOTIFY aros_command`; the holder takes the row and sends
//!   the message down its link. Rows are also swept every [`SWEEP`], so a
//!   notification lost in a reconnect delays a command by at most that. An
//!   e-stop is latched in `robots.estop` before it is relayed, so even a
//!   command lost with its replica is sent again at the agent's next hello.
//! * **Live events** for `/api/v1/live`: `NOTIFY aros_live` with the
//!   events and their origin, as many events per notification as fit and
//!   the notifications of up to [`PUBLISH_BATCH`] events in one statement
//!   (a fleet at 25 Hz makes tens of thousands of events a second); every
//!   other replica passes them to its own dashboards. A replica publishes
//!   only while another one has dashboards watching: a replica with
//!   watchers says so (`NOTIFY aros_watch`) when one connects and every
//!   [`HEARTBEAT`] while any stays, and its peers publish until
//!   [`WATCH_TTL`] after they last heard it (and for that long after they
//!   start, or after their listener reconnects, since they may have
//!   missed it). A fleet with no dashboard open elsewhere sends nothing
//!   through PostgreSQL for them.
//! * **Simulation stops**: a simulation runs on the replica that queued it;
//!   a stop pressed elsewhere is `NOTIFY aros_cancel` with its trial id.
//!
//! On SQLite (one process) there are no peers and this is all local.

use crate::live_event::LiveEvent;
use crate::store::db::{now, Backend, Pool};
use aros_agent::link::ServerMsg;
use serde::{Deserialize, Serialize};
use sqlx::postgres::{PgListener, PgPool, PgPoolOptions};
use std::time::Duration;
use tokio::sync::mpsc;

/// How often a replica renews its robots' presence rows and sweeps its commands.
pub const HEARTBEAT: Duration = Duration::from_secs(2);
/// A presence row not renewed for this long is a dead replica's.
pub const PRESENCE_TTL: Duration = Duration::from_secs(10);
/// How often a replica looks for commands it was not notified of.
pub const SWEEP: Duration = Duration::from_secs(2);
/// A command not taken for this long (its robot's replica died) is dropped.
const COMMAND_TTL: f64 = 60.0;
/// How long after another replica last said it has watchers this one
/// publishes its live events (three heartbeats: one lost is not a gap).
pub const WATCH_TTL: Duration = Duration::from_secs(6);
/// PostgreSQL's NOTIFY payload limit is 8000 bytes.
const MAX_PAYLOAD: usize = 7900;
/// Live events waiting to be published; past it they are dropped, as a
/// slow dashboard's are.
const PUBLISH_QUEUE: usize = 4096;
/// Live events published in one statement (one transaction) at most.
const PUBLISH_BATCH: usize = 1024;

const LIVE_CHANNEL: &str = "aros_live";
const COMMAND_CHANNEL: &str = "aros_command";
const CANCEL_CHANNEL: &str = "aros_cancel";
const WATCH_CHANNEL: &str = "aros_watch";

/// What one replica asks of the replica that holds a robot's link.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "relay", rename_all = "snake_case")]
pub enum Relay {
    /// Send this message down the link.
    Send { msg: ServerMsg },
    /// Close the session (`conn`: only that connection), telling the agent why.
    Close { conn: Option<u64>, reason: String },
}

/// Live events as they cross replicas: one `aros_live` notification's
/// payload, written by [`notes`].
#[derive(Debug, Serialize, Deserialize)]
struct LiveNote {
    origin: String,
    events: Vec<LiveEvent>,
}

/// How every payload of `origin`'s notes begins ([`notes`] writes it so),
/// for the listener to skip its own replica's without parsing them.
fn note_head(origin: &str) -> String {
    format!("{{\"origin\":{},\"events\":[", serde_json::Value::String(origin.to_string()))
}

/// This replica's side of the shared database; a no-op on SQLite.
#[derive(Clone)]
pub struct Replicas {
    /// A random name of this process, in its presence rows and notifications.
    pub id: String,
    peers: Option<Peers>,
}

#[derive(Clone)]
struct Peers {
    pg: PgPool,
    publish: mpsc::Sender<LiveEvent>,
    watched: Watched,
}

/// Until when another replica's dashboards are known to watch, as
/// milliseconds since this process's clock's origin (one atomic: every
/// live event reads it).
#[derive(Clone)]
struct Watched {
    origin: std::time::Instant,
    until_ms: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl Watched {
    fn new() -> Self {
        let w = Self { origin: std::time::Instant::now(), until_ms: Default::default() };
        w.extend();
        w
    }

    fn now_ms(&self) -> u64 {
        self.origin.elapsed().as_millis() as u64
    }

    /// Another replica watches (or may): publish for [`WATCH_TTL`] more.
    fn extend(&self) {
        let until = self.now_ms() + WATCH_TTL.as_millis() as u64;
        self.until_ms.fetch_max(until, std::sync::atomic::Ordering::Relaxed);
    }

    fn now(&self) -> bool {
        self.now_ms() < self.until_ms.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Why a relay failed.
#[derive(Debug, thiserror::Error)]
pub enum RelayError {
    #[error("cannot relay to the robot's replica: {0}")]
    Storage(#[from] sqlx::Error),
    #[error("cannot encode the command: {0}")]
    Encode(#[from] serde_json::Error),
}

/// What a replica's listener hands to the service.
pub enum Incoming {
    /// A relayed command for a robot this replica holds.
    Command { robot_id: i64, relay: Relay },
    /// Another replica's live event.
    Live(LiveEvent),
    /// A stop of simulation trial `id`, which may be running here.
    Cancel(i64),
}

impl Replicas {
    /// A single process's (SQLite): no peers.
    pub fn alone() -> Self {
        Self { id: replica_id(), peers: None }
    }

    /// Joins the replicas on `db` when it is PostgreSQL; the listener's
    /// messages arrive on the returned receiver.
    pub async fn join(db: &str, pool: &Pool) -> Result<(Self, Option<mpsc::Receiver<Incoming>>), sqlx::Error> {
        if Backend::of_pool(pool) != Backend::Postgres {
            return Ok((Self::alone(), None));
        }
        let id = replica_id();
        let pg = PgPoolOptions::new().max_connections(4).connect(db).await?;
        let mut listener = PgListener::connect(db).await?;
        listener.listen_all([LIVE_CHANNEL, COMMAND_CHANNEL, CANCEL_CHANNEL, WATCH_CHANNEL]).await?;
        let (publish, publish_rx) = mpsc::channel(PUBLISH_QUEUE);
        let (incoming, incoming_rx) = mpsc::channel(1024);
        let watched = Watched::new();
        tokio::spawn(publisher(pg.clone(), id.clone(), publish_rx));
        tokio::spawn(listen(pg.clone(), id.clone(), listener, incoming, watched.clone()));
        Ok((Self { id, peers: Some(Peers { pg, publish, watched }) }, Some(incoming_rx)))
    }

    /// True while another replica's dashboards may watch live events.
    pub fn watched(&self) -> bool {
        self.peers.as_ref().is_some_and(|p| p.watched.now())
    }

    /// Passes a live event to the other replicas' dashboards, if any
    /// watch ([`Replicas::watched`]); never waits.
    pub fn publish(&self, event: &LiveEvent) {
        if let Some(p) = self.peers.as_ref().filter(|p| p.watched.now()) {
            if p.publish.try_send(event.clone()).is_ok() {
                metrics::counter!(crate::monitoring::REPLICA_NOTIFICATIONS, "kind" => "live").increment(1);
            }
        }
    }

    /// Tells the other replicas that dashboards watch here, so that they
    /// publish their live events: when one connects (before it is served)
    /// and every [`HEARTBEAT`] while any stays.
    pub async fn watching(&self) -> Result<(), sqlx::Error> {
        if let Some(p) = &self.peers {
            sqlx::query("SELECT pg_notify($1, $2)").bind(WATCH_CHANNEL).bind(&self.id).execute(&p.pg).await?;
            metrics::counter!(crate::monitoring::REPLICA_NOTIFICATIONS, "kind" => "watching").increment(1);
        }
        Ok(())
    }

    /// Records that this replica now holds `robot_id`'s link (connection
    /// `conn`); returns the replica and connection it replaces, if another
    /// replica held it.
    pub async fn hold(&self, robot_id: i64, conn: u64) -> Result<Option<(String, u64)>, sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(None) };
        let before: Option<(String, i64, f64)> =
            sqlx::query_as("SELECT replica, conn, seen FROM agent_presence WHERE robot_id = $1").bind(robot_id).fetch_optional(&p.pg).await?;
        sqlx::query(
            "INSERT INTO agent_presence (robot_id, replica, conn, seen) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (robot_id) DO UPDATE SET replica = excluded.replica, conn = excluded.conn, seen = excluded.seen",
        )
        .bind(robot_id)
        .bind(&self.id)
        .bind(conn as i64)
        .bind(now())
        .execute(&p.pg)
        .await?;
        Ok(before.filter(|(r, _, seen)| *r != self.id && fresh(*seen)).map(|(r, c, _)| (r, c as u64)))
    }

    /// Records that connection `conn` of `robot_id` ended here.
    pub async fn release(&self, robot_id: i64, conn: u64) -> Result<(), sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(()) };
        sqlx::query("DELETE FROM agent_presence WHERE robot_id = $1 AND replica = $2 AND conn = $3")
            .bind(robot_id)
            .bind(&self.id)
            .bind(conn as i64)
            .execute(&p.pg)
            .await?;
        Ok(())
    }

    /// Renews the presence of the robots this replica holds.
    pub async fn renew(&self, held: &[i64]) -> Result<(), sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(()) };
        if held.is_empty() {
            return Ok(());
        }
        let ids: Vec<i64> = held.to_vec();
        sqlx::query("UPDATE agent_presence SET seen = $1 WHERE replica = $2 AND robot_id = ANY($3)")
            .bind(now())
            .bind(&self.id)
            .bind(ids)
            .execute(&p.pg)
            .await?;
        Ok(())
    }

    /// The replica that holds `robot_id`'s link, if another one does.
    pub async fn holder(&self, robot_id: i64) -> Result<Option<String>, sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(None) };
        let row: Option<(String, f64)> =
            sqlx::query_as("SELECT replica, seen FROM agent_presence WHERE robot_id = $1").bind(robot_id).fetch_optional(&p.pg).await?;
        Ok(row.filter(|(r, seen)| *r != self.id && fresh(*seen)).map(|(r, _)| r))
    }

    /// The robots whose link another live replica holds.
    pub async fn held_elsewhere(&self) -> Result<Vec<i64>, sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(Vec::new()) };
        let rows: Vec<(i64,)> = sqlx::query_as("SELECT robot_id FROM agent_presence WHERE replica <> $1 AND seen > $2")
            .bind(&self.id)
            .bind(now() - PRESENCE_TTL.as_secs_f64())
            .fetch_all(&p.pg)
            .await?;
        Ok(rows.into_iter().map(|(r,)| r).collect())
    }

    /// Asks every replica to cancel simulation `trial_id` if it runs it.
    pub async fn cancel_simulation(&self, trial_id: i64) -> Result<(), sqlx::Error> {
        let Some(p) = &self.peers else { return Ok(()) };
        sqlx::query("SELECT pg_notify($1, $2)").bind(CANCEL_CHANNEL).bind(trial_id.to_string()).execute(&p.pg).await?;
        metrics::counter!(crate::monitoring::REPLICA_NOTIFICATIONS, "kind" => "cancel").increment(1);
        Ok(())
    }

    /// Hands `relay` for `robot_id` to `replica` (which holds its link).
    pub async fn relay(&self, replica: &str, robot_id: i64, relay: &Relay) -> Result<(), RelayError> {
        let Some(p) = &self.peers else { return Ok(()) };
        let body = serde_json::to_string(relay)?;
        let mut tx = p.pg.begin().await?;
        let (id,): (i64,) = sqlx::query_as("INSERT INTO agent_commands (replica, robot_id, body, created_at) VALUES ($1, $2, $3, $4) RETURNING id")
            .bind(replica)
            .bind(robot_id)
            .bind(body)
            .bind(now())
            .fetch_one(&mut *tx)
            .await?;
        sqlx::query("SELECT pg_notify($1, $2)").bind(COMMAND_CHANNEL).bind(format!("{replica} {id}")).execute(&mut *tx).await?;
        tx.commit().await?;
        metrics::counter!(crate::monitoring::REPLICA_NOTIFICATIONS, "kind" => "command").increment(1);
        Ok(())
    }
}

/// A presence renewed within [`PRESENCE_TTL`].
fn fresh(seen: f64) -> bool {
    now() - seen < PRESENCE_TTL.as_secs_f64()
}

fn replica_id() -> String {
    use rand::Rng;
    format!("{:016x}", rand::rng().random::<u64>())
}

/// Publishes live events: what waits (up to [`PUBLISH_BATCH`] events) as
/// [`notes`], all of them in one statement. One notification per event
/// takes a transaction each, and at 1000 agents at 25 Hz such a publisher
/// keeps up with about 4 000 of their 29 000 events a second (the rest
/// are dropped at its queue) while PostgreSQL commits each (the ingest
/// benchmark, docs/ingest.md).
async fn publisher(pg: PgPool, origin: String, mut rx: mpsc::Receiver<LiveEvent>) {
    let mut events = Vec::with_capacity(PUBLISH_BATCH);
    while rx.recv_many(&mut events, PUBLISH_BATCH).await > 0 {
        let payloads = notes(&origin, events.drain(..));
        // Notifications of one transaction are delivered in the order sent.
        let _ = sqlx::query("SELECT pg_notify($1, p) FROM UNNEST($2::text[]) AS p").bind(LIVE_CHANNEL).bind(payloads).execute(&pg).await;
    }
}

/// `origin`'s `events`, in order, as [`LiveNote`] payloads of at most
/// [`MAX_PAYLOAD`] bytes, each holding as many events as fit: a
/// `samples` event too large for one is split ([`fit`]); anything else
/// too large is left to this replica's own dashboards.
fn notes(origin: &str, events: impl IntoIterator<Item = LiveEvent>) -> Vec<String> {
    let head = note_head(origin);
    // Room for one event's JSON in a payload of its own (`]}` closes it).
    let room = MAX_PAYLOAD - head.len() - 2;
    let mut out = Vec::new();
    let mut note = head.clone();
    for json in events.into_iter().flat_map(|e| fit(e, room)) {
        if note.len() + 1 + json.len() + 2 > MAX_PAYLOAD {
            note.push_str("]}");
            out.push(std::mem::replace(&mut note, head.clone()));
        }
        if note.len() > head.len() {
            note.push(',');
        }
        note.push_str(&json);
    }
    if note.len() > head.len() {
        note.push_str("]}");
        out.push(note);
    }
    out
}

/// `event`'s JSON, as the JSON of events of at most `room` bytes each: a
/// `samples` event is split into halves until they fit; anything else
/// that does not fit is dropped (left to this replica's own dashboards).
fn fit(event: LiveEvent, room: usize) -> Vec<String> {
    let Ok(json) = serde_json::to_string(&event) else { return Vec::new() };
    if json.len() <= room {
        return vec![json];
    }
    let LiveEvent::Samples { robot_id, trial_id, mut samples } = event else { return Vec::new() };
    if samples.len() < 2 {
        return Vec::new();
    }
    let rest = samples.split_off(samples.len() / 2);
    let mut out = fit(LiveEvent::Samples { robot_id, trial_id, samples }, room);
    out.extend(fit(LiveEvent::Samples { robot_id, trial_id, samples: rest }, room));
    out
}

/// Receives notifications; takes this replica's commands (notified or
/// swept) and other replicas' live events.
async fn listen(pg: PgPool, me: String, mut listener: PgListener, out: mpsc::Sender<Incoming>, watched: Watched) {
    let mut sweep = tokio::time::interval(SWEEP);
    // This replica's own notes come back too: skipped unparsed.
    let own = note_head(&me);
    loop {
        let note = tokio::select! {
            _ = sweep.tick() => {
                let _ = take_commands(&pg, &me, None, &out).await;
                continue;
            }
            n = listener.try_recv() => n,
        };
        match note {
            Ok(Some(n)) if n.channel() == LIVE_CHANNEL => {
                if n.payload().starts_with(&own) {
                    continue;
                }
                if let Ok(note) = serde_json::from_str::<LiveNote>(n.payload()) {
                    for event in note.events {
                        if out.send(Incoming::Live(event)).await.is_err() {
                            return;
                        }
                    }
                }
            }
            Ok(Some(n)) if n.channel() == WATCH_CHANNEL => {
                if n.payload() != me {
                    watched.extend();
                }
            }
            Ok(Some(n)) if n.channel() == CANCEL_CHANNEL => {
                if let Ok(id) = n.payload().parse::<i64>() {
                    if out.send(Incoming::Cancel(id)).await.is_err() {
                        return;
                    }
                }
            }
            Ok(Some(n)) => {
                let mut parts = n.payload().split(' ');
                if parts.next() == Some(me.as_str()) {
                    let id = parts.next().and_then(|s| s.parse::<i64>().ok());
                    let _ = take_commands(&pg, &me, id, &out).await;
                }
            }
            // The connection was lost and is back: what was notified in
            // between is swept now, and peers may have said they watch.
            Ok(None) => {
                watched.extend();
                let _ = take_commands(&pg, &me, None, &out).await;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(500)).await,
        }
        if out.is_closed() {
            return;
        }
    }
}

/// Takes (deletes and hands on) this replica's command `id`, or all of
/// them; drops any replica's commands older than [`COMMAND_TTL`].
async fn take_commands(pg: &PgPool, me: &str, id: Option<i64>, out: &mpsc::Sender<Incoming>) -> Result<(), sqlx::Error> {
    let rows: Vec<(i64, String)> = match id {
        Some(id) => {
            sqlx::query_as("DELETE FROM agent_commands WHERE id = $1 AND replica = $2 RETURNING robot_id, body").bind(id).bind(me).fetch_all(pg).await?
        }
        None => {
            sqlx::query("DELETE FROM agent_commands WHERE created_at < $1").bind(now() - COMMAND_TTL).execute(pg).await?;
            sqlx::query_as("DELETE FROM agent_commands WHERE replica = $1 RETURNING robot_id, body").bind(me).fetch_all(pg).await?
        }
    };
    for (robot_id, body) in rows {
        if let Ok(relay) = serde_json::from_str::<Relay>(&body) {
            let _ = out.send(Incoming::Command { robot_id, relay }).await;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_events_cross_in_notes_that_fit_and_keep_every_event_in_order() {
        use crate::live_event::LiveSample;
        use aros_agent::orchard::Segment;
        let sample = |i: usize| LiveSample {
            t: Some(i as f64 * 0.04),
            x_est: Some(1.234567),
            y_est: Some(-0.5),
            theta_est: Some(0.1),
            e_x: Some(0.01),
            e_y: Some(-0.02),
            e_theta: Some(0.003),
            v_cmd: Some(0.88),
            omega_cmd: Some(0.0),
            v_ref: Some(0.88),
            omega_ref: Some(0.0),
            solve_us: Some(i as f64),
            segment: Segment::Straight,
        };
        // A fleet's traffic: one-sample events of many trials, an e-stop,
        // and one samples event far larger than a notification.
        let mut events: Vec<LiveEvent> = (0..300).map(|i| LiveEvent::Samples { robot_id: i % 7, trial_id: i % 7, samples: vec![sample(i as usize)] }).collect();
        events.insert(150, LiveEvent::Estop { robot_id: 1, estop: true });
        events.push(LiveEvent::Samples { robot_id: 3, trial_id: 9, samples: (1000..1400).map(sample).collect() });
        let origin = "0123456789abcdef";
        let payloads = notes(origin, events.clone());
        let mut got = Vec::new();
        for p in &payloads {
            assert!(p.len() <= MAX_PAYLOAD, "a payload of {} bytes", p.len());
            assert!(p.starts_with(&note_head(origin)), "the listener tells its own notes by their head: {}", &p[..40]);
            let note: LiveNote = serde_json::from_str(p).expect("a note parses");
            assert_eq!(note.origin, origin);
            got.extend(note.events);
        }
        assert!(payloads.len() < 40, "{} notes for {} events: many events per note", payloads.len(), events.len());
        // Every event, in order; the large one as parts that keep every sample.
        assert_eq!(&got[..301], &events[..301]);
        let mut seen = Vec::new();
        for e in &got[301..] {
            let LiveEvent::Samples { trial_id: 9, samples, .. } = e else { panic!("not trial 9's samples: {e:?}") };
            seen.extend(samples.iter().map(|s| s.solve_us.unwrap() as usize));
        }
        assert_eq!(seen, (1000..1400).collect::<Vec<_>>());
        assert!(notes(origin, Vec::new()).is_empty());
    }

    #[test]
    fn relays_round_trip_as_json() {
        for r in [Relay::Send { msg: ServerMsg::Estop }, Relay::Close { conn: Some(4), reason: "replaced".into() }] {
            let s = serde_json::to_string(&r).unwrap();
            assert_eq!(serde_json::from_str::<Relay>(&s).unwrap(), r);
        }
    }
}
