//! Shared state of the service: the database, the connected agents, the
//! live event bus, and the simulation slots.

use aros_agent::link::ServerMsg;
use serde_json::Value;
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tokio::sync::{broadcast, mpsc, Semaphore};

/// Connected agents: robot id → (connection number, outbox).
pub type AgentMap = Arc<Mutex<HashMap<i64, (u64, mpsc::UnboundedSender<ServerMsg>)>>>;

#[derive(Clone)]
pub struct AppState {
    pub pool: SqlitePool,
    /// Bounds concurrent in-process simulations to the cores.
    pub sim_slots: Arc<Semaphore>,
    /// Connected agents by robot id, with a connection number.
    pub agents: AgentMap,
    /// Events for `/api/v1/live`.
    pub live: broadcast::Sender<Value>,
}

impl AppState {
    pub fn new(pool: SqlitePool) -> Self {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        Self { pool, sim_slots: Arc::new(Semaphore::new(cores)), agents: Arc::default(), live: broadcast::channel(1024).0 }
    }

    /// Sends a message to a robot's agent; false when it is offline.
    pub fn send_to(&self, robot_id: i64, msg: ServerMsg) -> bool {
        self.agents.lock().expect("agents lock").get(&robot_id).is_some_and(|(_, tx)| tx.send(msg).is_ok())
    }

    pub fn online(&self, robot_id: i64) -> bool {
        self.agents.lock().expect("agents lock").contains_key(&robot_id)
    }
}
