//! Shared state of the service.

use sqlx::SqlitePool;
use std::sync::Arc;
use tokio::sync::Semaphore;

#[derive(Clone)]
pub struct AppState {
    pub pool: SqlitePool,
    /// Bounds concurrent in-process simulations to the cores.
    pub sim_slots: Arc<Semaphore>,
}

impl AppState {
    pub fn new(pool: SqlitePool) -> Self {
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(2);
        Self {
            pool,
            sim_slots: Arc::new(Semaphore::new(cores)),
        }
    }
}
