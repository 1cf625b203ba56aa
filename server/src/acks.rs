//! A link session's acknowledger: the batches an agent has sent and the
//! writer has not yet committed, answered in order.
//!
//! A session hands each telemetry batch to [`crate::ingest`] and goes on
//! reading its agent's next message; [`Acks`] waits for the commits in the
//! order the batches came and sends each `ack` (or `error`) then. So one
//! agent's batches can share a round with each other, not only with other
//! agents': a session's throughput is no longer one batch per commit, and a
//! 25 Hz agent keeps up even when a round takes longer than 40 ms.
//!
//! At most [`IN_FLIGHT`] batches per session wait; the next one waits for
//! room, so an agent that outruns the writer is slowed through TCP.
//! [`Acks::flush`] waits until everything before it is answered: a trial's
//! end report is checked against what is stored, so it is handled only
//! after the telemetry sent before it.

use crate::ingest::Pending;
use crate::live_event::{LiveEvent, LiveSample};
use crate::state::AppState;
use aros_agent::link::ServerMsg;
use tokio::sync::{mpsc, oneshot};

/// Batches of one session waiting for their commit.
pub const IN_FLIGHT: usize = 64;

enum Item {
    Batch { trial_id: i64, pending: Pending, live: Option<Vec<LiveSample>> },
    Flush(oneshot::Sender<()>),
}

/// The session's end of the acknowledger.
pub struct Acks {
    items: mpsc::Sender<Item>,
    task: tokio::task::JoinHandle<()>,
}

impl Acks {
    /// Starts the acknowledger of `robot_id`'s session; replies go to `reply`.
    pub fn start(st: AppState, robot_id: i64, reply: mpsc::Sender<ServerMsg>) -> Self {
        let (items, mut rx) = mpsc::channel::<Item>(IN_FLIGHT);
        let task = tokio::spawn(async move {
            while let Some(item) = rx.recv().await {
                match item {
                    Item::Flush(done) => {
                        let _ = done.send(());
                    }
                    Item::Batch { trial_id, pending, live } => match pending.answer().await {
                        Ok(upto) => {
                            // Stored: the dashboards' live charts get every
                            // sample (not only the few-hertz status); with
                            // replicas, a dashboard may be on another one.
                            if let Some(samples) = live {
                                st.publish(LiveEvent::Samples { robot_id, trial_id, samples });
                            }
                            if let Some(upto) = upto {
                                let _ = reply.send(ServerMsg::Ack { trial_id, upto: upto as u64 }).await;
                            }
                        }
                        Err(e) => {
                            let _ = reply.send(ServerMsg::Error { message: crate::error::clip(&e.to_string()) }).await;
                        }
                    },
                }
            }
        });
        Self { items, task }
    }

    /// Queues a submitted batch's answer (waiting for room); `live` is
    /// published once it is stored.
    pub async fn push(&self, trial_id: i64, pending: Pending, live: Option<Vec<LiveSample>>) {
        let _ = self.items.send(Item::Batch { trial_id, pending, live }).await;
    }

    /// Waits until every batch queued before is answered.
    pub async fn flush(&self) {
        let (done, wait) = oneshot::channel();
        if self.items.send(Item::Flush(done)).await.is_ok() {
            let _ = wait.await;
        }
    }

    /// Answers what is queued, then stops.
    pub async fn finish(self) {
        drop(self.items);
        let _ = self.task.await;
    }
}
