//! Safety commands go to the robot first, to storage second.
//!
//! An e-stop is sent to every live session of the robots it names (on this
//! replica at once, on others through [`crate::store::replicas`]) before anything
//! is written. Then [`LatchStore`] stores the latch and its audit entry on a
//! task of its own, retrying until the write succeeds: a database that is
//! down, locked by the telemetry writer or out of space can delay the
//! record, never the stop, and never undo it. While a latch waits to be
//! stored, a robot that reconnects gets it from memory
//! ([`LatchStore::pending_for`]), the dashboard is told
//! ([`crate::live_event::LiveEvent::Storage`]) and `/api/v1/health/ready`
//! reports it.
//!
//! A release is the one safety command that needs the store first: a
//! release that was lost would leave the robot latched with nobody knowing
//! why, and a latch stored after a release would undo it. So a release
//! waits for every pending latch to be stored ([`LatchStore::flush`]) and
//! is refused while the store is failing.

use crate::audit::{self, Action, Target};
use crate::auth::Actor;
use crate::live_event::{LiveEvent, StoragePart};
use crate::store::db::Pool;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// Which robots a latch covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Latch {
    Robot(i64),
    Fleet,
}

/// What storing a latch came to, as its first attempt saw it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stored {
    /// Stored: the robots now latched in the database.
    Yes(Vec<i64>),
    /// The robot does not exist (nothing was latched).
    NoSuchRobot,
    /// Not yet: the write failed with this and is being retried.
    Retrying(String),
}

/// The first retry's delay, doubled after each failure up to [`RETRY_MAX`].
pub const RETRY_FIRST: Duration = Duration::from_millis(50);
pub const RETRY_MAX: Duration = Duration::from_secs(2);

struct Job {
    latch: Latch,
    actor: Actor,
    detail: String,
    /// UNIX seconds of the press, for the audit entry.
    at: f64,
    first: Option<oneshot::Sender<Stored>>,
}

#[derive(Default)]
struct Pending {
    robots: HashMap<i64, usize>,
    fleet: usize,
}

impl Pending {
    fn total(&self) -> usize {
        self.fleet + self.robots.values().sum::<usize>()
    }

    fn add(&mut self, latch: Latch) {
        match latch {
            Latch::Fleet => self.fleet += 1,
            Latch::Robot(id) => *self.robots.entry(id).or_default() += 1,
        }
    }

    fn remove(&mut self, latch: Latch) {
        match latch {
            Latch::Fleet => self.fleet = self.fleet.saturating_sub(1),
            Latch::Robot(id) => {
                if let Some(n) = self.robots.get_mut(&id) {
                    *n -= 1;
                    if *n == 0 {
                        self.robots.remove(&id);
                    }
                }
            }
        }
    }
}

struct Shared {
    pending: Mutex<Pending>,
    /// The number of latches waiting, for [`LatchStore::flush`].
    waiting: watch::Sender<usize>,
    /// The store's last error while it fails; none once it succeeds.
    fault: Mutex<Option<String>>,
}

/// The latches waiting to be stored, and the task that stores them.
#[derive(Clone)]
pub struct LatchStore {
    jobs: mpsc::UnboundedSender<Job>,
    shared: Arc<Shared>,
}

/// Why a release could not go ahead.
#[derive(Debug, thiserror::Error)]
pub enum FlushError {
    #[error("{count} e-stop latch(es) are not stored yet ({fault}); a release waits for them so that it cannot be undone")]
    Pending { count: usize, fault: String },
}

impl LatchStore {
    /// Starts the store's task on `pool`; its faults and recoveries go to
    /// the dashboards on `live`.
    pub fn start(pool: Pool, live: broadcast::Sender<LiveEvent>) -> Self {
        let (jobs, rx) = mpsc::unbounded_channel();
        let shared = Arc::new(Shared { pending: Mutex::default(), waiting: watch::channel(0).0, fault: Mutex::default() });
        tokio::spawn(run(pool, live, shared.clone(), rx));
        Self { jobs, shared }
    }

    /// Queues a latch (already sent to the robots) to be stored with its
    /// audit entry; the receiver tells the first attempt's outcome.
    pub fn latch(&self, latch: Latch, actor: Actor, detail: String) -> oneshot::Receiver<Stored> {
        let (tx, rx) = oneshot::channel();
        {
            let mut p = self.shared.pending.lock().expect("latch lock");
            p.add(latch);
            self.shared.waiting.send_replace(p.total());
        }
        let job = Job { latch, actor, detail, at: crate::store::db::now(), first: Some(tx) };
        // The task lives as long as the runtime; a send fails only at shutdown.
        let _ = self.jobs.send(job);
        rx
    }

    /// Whether a latch covering `robot_id` waits to be stored.
    pub fn pending_for(&self, robot_id: i64) -> bool {
        let p = self.shared.pending.lock().expect("latch lock");
        p.fleet > 0 || p.robots.contains_key(&robot_id)
    }

    /// How many latches wait to be stored, and the store's last error.
    pub fn backlog(&self) -> (usize, Option<String>) {
        (*self.shared.waiting.borrow(), self.shared.fault.lock().expect("latch lock").clone())
    }

    /// Waits up to `within` for every pending latch to be stored.
    pub async fn flush(&self, within: Duration) -> Result<(), FlushError> {
        let mut rx = self.shared.waiting.subscribe();
        let drained = tokio::time::timeout(within, rx.wait_for(|n| *n == 0)).await;
        match drained {
            Ok(Ok(_)) => Ok(()),
            _ => {
                let (count, fault) = self.backlog();
                Err(FlushError::Pending { count, fault: fault.unwrap_or_else(|| "the database is slow".into()) })
            }
        }
    }
}

/// Stores each latch in turn, retrying each until it lands, so that they
/// are stored in the order they were pressed.
async fn run(pool: Pool, live: broadcast::Sender<LiveEvent>, shared: Arc<Shared>, mut rx: mpsc::UnboundedReceiver<Job>) {
    while let Some(mut job) = rx.recv().await {
        let mut delay = RETRY_FIRST;
        loop {
            match store(&pool, &job).await {
                Ok(outcome) => {
                    if let Some(tx) = job.first.take() {
                        let _ = tx.send(outcome);
                    }
                    let recovered = shared.fault.lock().expect("latch lock").take().is_some();
                    if recovered {
                        let _ = live.send(LiveEvent::Storage { part: StoragePart::Latches, fault: None, pending_latches: 0 });
                    }
                    break;
                }
                Err(e) => {
                    let msg = e.to_string();
                    if let Some(tx) = job.first.take() {
                        let _ = tx.send(Stored::Retrying(msg.clone()));
                    }
                    let first_fault = shared.fault.lock().expect("latch lock").replace(msg.clone()).is_none();
                    if first_fault {
                        tracing::warn!(error = %msg, "an e-stop latch is not stored yet; retrying");
                        let pending = *shared.waiting.borrow();
                        let _ = live.send(LiveEvent::Storage { part: StoragePart::Latches, fault: Some(msg), pending_latches: pending });
                    }
                    tokio::time::sleep(delay).await;
                    delay = (delay * 2).min(RETRY_MAX);
                }
            }
        }
        let mut p = shared.pending.lock().expect("latch lock");
        p.remove(job.latch);
        shared.waiting.send_replace(p.total());
    }
}

/// One attempt: the latch and its audit entry in one transaction.
async fn store(pool: &Pool, job: &Job) -> Result<Stored, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let outcome = match job.latch {
        Latch::Robot(id) => {
            let n = sqlx::query("UPDATE robots SET estop = 1 WHERE id = $1").bind(id).execute(&mut *tx).await?.rows_affected();
            if n == 0 {
                return Ok(Stored::NoSuchRobot);
            }
            audit::write(&mut *tx, job.at, &job.actor, Action::Estop, Target::robot(id).detail(job.detail.clone())).await?;
            Stored::Yes(vec![id])
        }
        Latch::Fleet => {
            let ids: Vec<(i64,)> = sqlx::query_as("UPDATE robots SET estop = 1 RETURNING id").fetch_all(&mut *tx).await?;
            let ids: Vec<i64> = ids.into_iter().map(|(i,)| i).collect();
            let detail = format!("{} robots latched; {}", ids.len(), job.detail);
            audit::write(&mut *tx, job.at, &job.actor, Action::EstopFleet, Target::default().detail(detail)).await?;
            Stored::Yes(ids)
        }
    };
    tx.commit().await?;
    Ok(outcome)
}
