//! Shared state of the service: the database, the link's writer, the
//! connected agents (one session per robot), the live event bus, and the
//! simulation queue.

use crate::ingest::Ingest;
use crate::sim_queue::SimQueue;
use aros_agent::link::ServerMsg;
use serde_json::Value;
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tokio::sync::{broadcast, mpsc, watch};

/// Commands (start, stop, e-stop, release) waiting for one agent. An agent
/// that leaves this many unread is not reading its link: it is
/// disconnected, and the e-stop latch is sent again when it reconnects.
pub const CONTROL_QUEUE: usize = 64;

/// The live link of one robot's agent.
pub struct AgentSession {
    /// Connection number, to tell a session from the one that replaced it.
    pub conn: u64,
    /// Server → agent commands, in order.
    pub control: mpsc::Sender<ServerMsg>,
    /// Set to a reason to close the session (replaced, revoked, not reading).
    pub kick: watch::Sender<Option<String>>,
}

/// Connected agents by robot id: at most one session per robot.
pub type AgentMap = Arc<Mutex<HashMap<i64, AgentSession>>>;

#[derive(Clone)]
pub struct AppState {
    pub pool: SqlitePool,
    /// The agent link's group-commit writer of telemetry and statuses.
    pub ingest: Ingest,
    /// Simulations: the bounded queue, its slots and cancel flags.
    pub sims: Arc<SimQueue>,
    /// Connected agents by robot id, with a connection number.
    pub agents: AgentMap,
    /// Events for `/api/v1/live`.
    pub live: broadcast::Sender<Value>,
    /// Rewrites sealed trials' telemetry into compact blocks.
    pub compactor: crate::telemetry::Compactor,
}

impl AppState {
    /// The state on `pool`; starts the link's writer (inside a Tokio runtime).
    pub fn new(pool: SqlitePool) -> Self {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        let ingest = Ingest::start(pool.clone());
        let compactor = crate::telemetry::Compactor::start(pool.clone());
        Self { pool, ingest, sims: Arc::new(SimQueue::new(cores)), agents: Arc::default(), live: broadcast::channel(1024).0, compactor }
    }

    /// Registers a new session of `robot_id`, closing the one it replaces
    /// (which is told why). Only one connection per robot is ever live, so
    /// an e-stop always reaches the connected agent.
    pub fn attach(&self, robot_id: i64, session: AgentSession) {
        let old = self.agents.lock().expect("agents lock").insert(robot_id, session);
        if let Some(old) = old {
            let _ = old.kick.send(Some("replaced by a newer connection of the same robot".into()));
        }
    }

    /// Removes `conn`'s session of `robot_id` if it is still the current one;
    /// true when it was (the robot is now offline).
    pub fn detach(&self, robot_id: i64, conn: u64) -> bool {
        let mut agents = self.agents.lock().expect("agents lock");
        if agents.get(&robot_id).is_some_and(|s| s.conn == conn) {
            agents.remove(&robot_id);
            return true;
        }
        false
    }

    /// Closes a robot's session, if any, telling the agent why.
    pub fn disconnect(&self, robot_id: i64, reason: &str) {
        if let Some(s) = self.agents.lock().expect("agents lock").get(&robot_id) {
            let _ = s.kick.send(Some(reason.to_string()));
        }
    }

    /// Sends a command to a robot's agent; false when it is offline. An
    /// agent whose command queue is full is not reading: it is disconnected
    /// (the latch is re-sent at its next hello) and this returns false.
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

    pub fn online(&self, robot_id: i64) -> bool {
        self.agents.lock().expect("agents lock").contains_key(&robot_id)
    }
}
