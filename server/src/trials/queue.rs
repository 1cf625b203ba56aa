//! The simulation queue: one slot per core, at most [`MAX_WAITING`] runs
//! waiting for one, and a cancel flag per unfinished run. The simulation runner
//! runs simulations through it; the trial stop endpoint cancels through it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore};

/// Simulations waiting for a slot, at most: room for one batch of all six
/// controllers over ten seeds, with a few to spare.
pub const MAX_WAITING: usize = 64;

/// How long a client refused by a full queue should wait [s] (`Retry-After`).
pub const RETRY_AFTER_S: u64 = 10;

/// The queue has no room for the runs asked for.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error("the simulation queue is full ({waiting} waiting, at most {MAX_WAITING}); retry later or stop a queued simulation")]
pub struct QueueFull {
    pub waiting: usize,
}

/// A cancel flag that a waiting task can also await.
#[derive(Default)]
pub struct Cancel {
    pub flag: AtomicBool,
    notify: Notify,
}

impl Cancel {
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::Relaxed);
        self.notify.notify_one();
    }
    pub fn is_set(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }
}

/// The simulation queue: slots (one per core), the count of waiting runs,
/// and the cancel flag of every unfinished run.
pub struct SimQueue {
    slots: Arc<Semaphore>,
    waiting: AtomicUsize,
    cancels: Mutex<HashMap<i64, Arc<Cancel>>>,
}

impl SimQueue {
    pub fn new(slots: usize) -> Self {
        Self { slots: Arc::new(Semaphore::new(slots.max(1))), waiting: AtomicUsize::new(0), cancels: Mutex::default() }
    }

    /// Reserves `n` places in the queue, or says how full it is.
    pub fn reserve(&self, n: usize) -> Result<(), QueueFull> {
        let mut cur = self.waiting.load(Ordering::Relaxed);
        loop {
            if cur + n > MAX_WAITING {
                return Err(QueueFull { waiting: cur });
            }
            match self.waiting.compare_exchange(cur, cur + n, Ordering::AcqRel, Ordering::Relaxed) {
                Ok(_) => return Ok(()),
                Err(now) => cur = now,
            }
        }
    }

    /// Cancels a queued or running simulation; false if it is not one.
    pub fn cancel(&self, id: i64) -> bool {
        self.cancels.lock().expect("cancels lock").get(&id).map(|c| c.cancel()).is_some()
    }

    /// Registers run `id` (after [`Self::reserve`]); returns its cancel flag.
    pub fn register(&self, id: i64) -> Arc<Cancel> {
        let c = Arc::new(Cancel::default());
        self.cancels.lock().expect("cancels lock").insert(id, c.clone());
        c
    }

    /// Gives back `n` reserved places that will not run.
    pub fn release(&self, n: usize) {
        self.waiting.fetch_sub(n, Ordering::AcqRel);
    }

    /// Waits for a slot, leaving the queue either way; None when the run was
    /// cancelled first.
    pub async fn slot(&self, cancel: &Cancel) -> Option<OwnedSemaphorePermit> {
        let slot = tokio::select! {
            s = self.slots.clone().acquire_owned() => s.ok(),
            _ = cancel.notify.notified() => None,
        };
        self.release(1);
        slot.filter(|_| !cancel.is_set())
    }

    /// Forgets a finished run.
    pub fn finish(&self, id: i64) {
        self.cancels.lock().expect("cancels lock").remove(&id);
    }

    /// Simulations waiting for a slot now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::Relaxed)
    }
}
