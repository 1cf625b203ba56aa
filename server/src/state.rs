//! Shared state of the service: the database, the link's writer, the
//! connected agents (one session per robot) and the workers they run on,
//! the live event bus, the simulation queue, and the other replicas on a
//! shared database.
//!
//! A robot's commands and the live events go through [`AppState::command`]
//! and [`AppState::publish`], which reach an agent or a dashboard on this
//! replica directly and on another one through [`crate::store::replicas`].

use crate::auth::KnownCredentials;
use crate::http::runtime::LinkRuntime;
use crate::live_event::LiveEvent;
use crate::safety::LatchStore;
use crate::store::db::Pool;
use crate::store::ingest::Ingest;
use crate::store::replicas::{Incoming, Relay, Replicas};
use crate::trials::queue::SimQueue;
use aros_agent::link::ServerMsg;
use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};
use tokio::sync::{broadcast, mpsc, watch};

/// Commands (start, stop, e-stop, release) waiting for one agent. An agent
/// that leaves this many unread is not reading its link: it is
/// disconnected, and the e-stop latch is sent again when it reconnects.
pub const CONTROL_QUEUE: usize = 64;

/// The live link of one robot's agent.
pub struct AgentLink {
    /// Connection number, to tell a session from the one that replaced it.
    pub conn: u64,
    /// Server → agent commands, in order.
    pub control: mpsc::Sender<ServerMsg>,
    /// Set to a reason to close the session (replaced, revoked, not reading).
    pub kick: watch::Sender<Option<String>>,
    /// The socket's writing half, for the e-stop ([`AppState::send_now`]).
    pub sink: crate::http::socket::Sink,
}

/// Connected agents by robot id: at most one session per robot.
pub type AgentMap = Arc<Mutex<HashMap<i64, AgentLink>>>;

#[derive(Clone)]
pub struct AppState {
    pub pool: Pool,
    /// The agent link's group-commit writer of telemetry and statuses.
    pub ingest: Ingest,
    /// Simulations: the bounded queue, its slots and cancel flags.
    pub sims: Arc<SimQueue>,
    /// Connected agents by robot id, with a connection number.
    pub agents: AgentMap,
    /// Events for `/api/v1/live`.
    pub live: broadcast::Sender<LiveEvent>,
    /// Rewrites sealed trials' telemetry into compact blocks.
    pub compactor: crate::store::telemetry::Compactor,
    /// The other replicas on the same PostgreSQL database, if any.
    pub replicas: Replicas,
    /// The workers the agent link's sessions run on, apart from the API's.
    pub link_runtime: LinkRuntime,
    /// E-stop latches sent to robots, being stored.
    pub latches: LatchStore,
    /// Credentials seen valid, for the e-stop.
    pub known: KnownCredentials,
    /// Failed sign-ins per account and address.
    pub throttle: Arc<crate::throttle::Throttle>,
    /// The latest live status of each robot linked here (the database
    /// holds it too, written at most once per status period).
    pub statuses: Arc<Mutex<HashMap<i64, aros_agent::link::LiveStatus>>>,
}

/// How long a safety command waits for another replica to take it before
/// it counts as not delivered (the latch is stored all the same).
pub const RELAY_WITHIN: std::time::Duration = std::time::Duration::from_secs(2);

impl AppState {
    /// The state on `pool`; starts the link's writer and the compactor,
    /// and with `replicas` from [`Replicas::join`] the relay of commands and
    /// live events between replicas (inside a Tokio runtime), and the
    /// sessions' workers, one per core; fails only when those cannot start.
    pub fn new(pool: Pool, (replicas, incoming): (Replicas, Option<mpsc::Receiver<Incoming>>)) -> std::io::Result<Self> {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        let sessions = LinkRuntime::start(cores)?;

        if crate::store::db::Backend::of_pool(&pool) == crate::store::db::Backend::Sqlite {
            crate::store::wal::start(pool.clone());
        }
        let compactor = crate::store::telemetry::Compactor::start(pool.clone());
        let live = broadcast::channel(1024).0;
        let ingest = Ingest::start(pool.clone(), live.clone());
        let latches = LatchStore::start(pool.clone(), live.clone());
        let st = Self {
            pool,
            ingest,
            sims: Arc::new(SimQueue::new(cores)),
            agents: Arc::default(),
            live,
            compactor,
            replicas,
            link_runtime: sessions,
            latches,
            known: KnownCredentials::default(),
            throttle: Arc::default(),
            statuses: Arc::default(),
        };
        if let Some(rx) = incoming {
            tokio::spawn(st.clone().relayed(rx));
            tokio::spawn(st.clone().heartbeat());
        }
        Ok(st)
    }

    /// Carries out what other replicas relay here.
    async fn relayed(self, mut rx: mpsc::Receiver<Incoming>) {
        while let Some(m) = rx.recv().await {
            match m {
                Incoming::Command { robot_id, relay: Relay::Send { msg: ServerMsg::Estop } } => {
                    let st = self.clone();
                    tokio::spawn(async move { st.send_now(robot_id, &ServerMsg::Estop).await });
                }
                Incoming::Command { robot_id, relay: Relay::Send { msg } } => {
                    self.send_to(robot_id, msg);
                }
                Incoming::Command { robot_id, relay: Relay::Close { conn, reason } } => {
                    let agents = self.agents.lock().expect("agents lock");
                    if let Some(s) = agents.get(&robot_id).filter(|s| conn.is_none_or(|c| c == s.conn)) {
                        let _ = s.kick.send(Some(reason));
                    }
                }
                Incoming::Live(event) => {
                    let _ = self.live.send(event);
                }
                Incoming::Cancel(id) => {
                    if self.sims.cancel(id) {
                        let _ = sqlx::query("UPDATE trials SET sealed = 1 WHERE id = $1").bind(id).execute(&self.pool).await;
                    }
                }
            }
        }
    }

    /// Renews the presence of this replica's sessions, and tells the
    /// other replicas while dashboards watch here.
    async fn heartbeat(self) {
        let mut tick = tokio::time::interval(crate::store::replicas::HEARTBEAT);
        loop {
            tick.tick().await;
            let held: Vec<i64> = self.agents.lock().expect("agents lock").keys().copied().collect();
            let _ = self.replicas.renew(&held).await;
            if self.live.receiver_count() > 0 {
                let _ = self.replicas.watching().await;
            }
        }
    }

    /// Sends a live event to every dashboard, on every replica.
    pub fn publish(&self, event: LiveEvent) {
        event.log();
        self.replicas.publish(&event);
        let _ = self.live.send(event);
    }

    /// Registers a new session of `robot_id`, closing the one it replaces
    /// here or on another replica (which is told why). Only one connection
    /// per robot is ever live, so an e-stop always reaches the connected
    /// agent.
    pub async fn attach(&self, robot_id: i64, session: AgentLink) {
        let conn = session.conn;
        let old = self.agents.lock().expect("agents lock").insert(robot_id, session);
        let replaced = "replaced by a newer connection of the same robot";
        if let Some(old) = old {
            let _ = old.kick.send(Some(replaced.into()));
        }
        if let Ok(Some((replica, old_conn))) = self.replicas.hold(robot_id, conn).await {
            let _ = self.replicas.relay(&replica, robot_id, &Relay::Close { conn: Some(old_conn), reason: replaced.into() }).await;
        }
    }

    /// Removes `conn`'s session of `robot_id` if it is still the current one;
    /// true when it was (the robot is now offline).
    pub async fn detach(&self, robot_id: i64, conn: u64) -> bool {
        let current = {
            let mut agents = self.agents.lock().expect("agents lock");
            let current = agents.get(&robot_id).is_some_and(|s| s.conn == conn);
            if current {
                agents.remove(&robot_id);
            }
            current
        };
        if current {
            let _ = self.replicas.release(robot_id, conn).await;
        }
        current
    }

    /// Closes a robot's session, here or on the replica that holds it,
    /// telling the agent why.
    pub async fn disconnect(&self, robot_id: i64, reason: &str) {
        if let Some(s) = self.agents.lock().expect("agents lock").get(&robot_id) {
            let _ = s.kick.send(Some(reason.to_string()));
        }
        if let Ok(Some(replica)) = self.replicas.holder(robot_id).await {
            let _ = self.replicas.relay(&replica, robot_id, &Relay::Close { conn: None, reason: reason.to_string() }).await;
        }
    }

    /// Sends a command to a robot's agent, on this replica or the one that
    /// holds its link; false when it is offline (or its replica cannot be
    /// reached).
    pub async fn command(&self, robot_id: i64, msg: ServerMsg) -> bool {
        if self.online_here(robot_id) {
            return self.send_to(robot_id, msg);
        }
        match self.replicas.holder(robot_id).await {
            Ok(Some(replica)) => self.replicas.relay(&replica, robot_id, &Relay::Send { msg }).await.is_ok(),
            _ => false,
        }
    }

    /// Sends a command to an agent on this replica; false when it is not
    /// here. An agent whose command queue is full is not reading: it is
    /// disconnected (the latch is re-sent at its next hello) and this
    /// returns false.
    pub fn send_to(&self, robot_id: i64, msg: ServerMsg) -> bool {
        let agents = self.agents.lock().expect("agents lock");
        let Some(s) = agents.get(&robot_id) else {
            return false;
        };
        match s.control.try_send(msg) {
            Ok(()) => true,
            Err(mpsc::error::TrySendError::Full(_)) => {
                let _ = s.kick.send(Some(format!("the agent left {CONTROL_QUEUE} commands unread")));
                false
            }
            Err(mpsc::error::TrySendError::Closed(_)) => false,
        }
    }

    /// [`Self::command`] for a safety command: sent on this replica at
    /// once, and given up as not delivered after [`RELAY_WITHIN`] when
    /// another replica cannot be reached.
    pub async fn command_now(&self, robot_id: i64, msg: ServerMsg) -> bool {
        if self.online_here(robot_id) {
            return self.send_now(robot_id, &msg).await;
        }
        tokio::time::timeout(RELAY_WITHIN, self.command(robot_id, msg)).await.unwrap_or(false)
    }

    /// Writes a safety command on the socket of `robot_id`'s session here
    /// from this task, between two of its outbox's frames
    /// ([`crate::http::socket::write_now`]); false when the robot is not here. A
    /// socket that cannot take it closes the session (the latch is sent
    /// again at the next hello).
    pub async fn send_now(&self, robot_id: i64, msg: &ServerMsg) -> bool {
        let sink = self.agents.lock().expect("agents lock").get(&robot_id).map(|s| (s.conn, s.sink.clone()));
        let Some((conn, sink)) = sink else { return false };
        if crate::http::socket::write_now(&sink, msg).await {
            return true;
        }
        if let Some(s) = self.agents.lock().expect("agents lock").get(&robot_id).filter(|s| s.conn == conn) {
            let _ = s.kick.send(Some("the link's socket did not take an e-stop in time".into()));
        }
        false
    }

    /// Writes `msg` to every agent connected to this replica at once
    /// ([`Self::send_now`]); returns the robots it reached.
    pub async fn send_to_all_here(&self, msg: &ServerMsg) -> Vec<i64> {
        let ids: Vec<i64> = self.agents.lock().expect("agents lock").keys().copied().collect();
        let sent = futures_util::future::join_all(ids.iter().map(|id| self.send_now(*id, msg))).await;
        ids.into_iter().zip(sent).filter_map(|(id, ok)| ok.then_some(id)).collect()
    }

    /// The robots held by other replicas, each sent `msg`, within
    /// [`RELAY_WITHIN`] in all; returns those it reached.
    pub async fn relay_to_all_elsewhere(&self, msg: &ServerMsg) -> Vec<i64> {
        let work = async {
            let mut reached = Vec::new();
            for id in self.replicas.held_elsewhere().await.unwrap_or_default() {
                if !self.online_here(id) && self.command(id, msg.clone()).await {
                    reached.push(id);
                }
            }
            reached
        };
        tokio::time::timeout(RELAY_WITHIN, work).await.unwrap_or_default()
    }

    /// True when the robot's agent is connected to this replica.
    pub fn online_here(&self, robot_id: i64) -> bool {
        self.agents.lock().expect("agents lock").contains_key(&robot_id)
    }

    /// True when the robot's agent is connected to any replica.
    pub async fn online(&self, robot_id: i64) -> bool {
        self.online_here(robot_id) || matches!(self.replicas.holder(robot_id).await, Ok(Some(_)))
    }

    /// The robots whose agents are connected to any replica.
    pub async fn online_robots(&self) -> HashSet<i64> {
        let mut ids: HashSet<i64> = self.agents.lock().expect("agents lock").keys().copied().collect();
        ids.extend(self.replicas.held_elsewhere().await.unwrap_or_default());
        ids
    }
}
