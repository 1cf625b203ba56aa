//! A link session's outbox: the one task that writes to the agent's
//! socket, in order, the replies (errors, an end report's acks), the acks
//! of the telemetry batches the writer has not yet committed, and at the
//! end the close frame; control messages (e-stop, commands) go first.
//!
//! A session hands each telemetry batch to [`crate::ingest`] and goes on
//! reading its agent's next message; the outbox waits for the commits in
//! the order the batches came and sends each `ack` (or `error`) then. So
//! one agent's batches can share a round with each other, not only with
//! other agents': a session's throughput is not one batch per commit, and a
//! 25 Hz agent keeps up even when a round takes longer than 40 ms. The
//! commit wakes this task, which writes the ack itself: one task wake-up
//! per ack, where a separate acknowledger handing acks to a socket writer
//! took two.
//!
//! At most [`QUEUE`] items per session wait; the next one waits for room,
//! so an agent that outruns the writer, or does not read, is slowed through
//! TCP. [`Outbox::flush`] waits until everything before it is answered: a
//! trial's end report is checked against what is stored, so it is handled
//! only after the telemetry sent before it. A frame that is not written
//! within [`SEND_TIMEOUT`] ends the outbox, and the session with it.

use crate::ingest::{IngestError, Pending};
use crate::live_event::{LiveEvent, LiveSample};
use crate::state::AppState;
use aros_agent::link::ServerMsg;
use axum::extract::ws::{CloseFrame, Message, WebSocket};
use futures_util::stream::SplitSink;
use futures_util::SinkExt;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};

/// Items (batches in flight, replies) waiting in one session's outbox.
pub const QUEUE: usize = 64;
/// A frame to the agent must be written within this.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);
/// WebSocket close code for a session the server ends (replaced, revoked, refused).
const CLOSE_POLICY: u16 = 4000;

/// The outbox has stopped: its socket failed or timed out.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error("the link's socket is closed")]
pub struct Closed;

enum Item {
    Reply(ServerMsg),
    Batch {
        trial_id: i64,
        pending: Pending,
        live: Option<Vec<LiveSample>>,
    },
    Flush(oneshot::Sender<()>),
    /// The last item: an error and a close frame with the reason, if any.
    Close(Option<String>),
}

/// A batch whose commit the outbox waits for.
struct Waiting {
    trial_id: i64,
    pending: Pending,
    live: Option<Vec<LiveSample>>,
}

/// The session's end of the outbox.
pub struct Outbox {
    items: mpsc::Sender<Item>,
    task: tokio::task::JoinHandle<()>,
}

impl Outbox {
    /// Starts `robot_id`'s session's outbox on its socket; `control` is
    /// the robot's control channel ([`crate::state::AgentSession`]).
    pub fn start(st: AppState, robot_id: i64, socket: SplitSink<WebSocket, Message>, control: mpsc::Receiver<ServerMsg>) -> Self {
        let (items, rx) = mpsc::channel::<Item>(QUEUE);
        let task = tokio::spawn(run(st, robot_id, socket, control, rx));
        Self { items, task }
    }

    /// Queues a reply after everything queued before (waiting for room).
    pub async fn reply(&self, msg: ServerMsg) -> Result<(), Closed> {
        self.items.send(Item::Reply(msg)).await.map_err(|_| Closed)
    }

    /// Queues a submitted batch's ack (waiting for room); `live` is
    /// published once it is stored.
    pub async fn push(&self, trial_id: i64, pending: Pending, live: Option<Vec<LiveSample>>) -> Result<(), Closed> {
        self.items.send(Item::Batch { trial_id, pending, live }).await.map_err(|_| Closed)
    }

    /// Waits until every batch queued before is answered.
    pub async fn flush(&self) {
        let (done, wait) = oneshot::channel();
        if self.items.send(Item::Flush(done)).await.is_ok() {
            let _ = wait.await;
        }
    }

    /// Answers what is queued, then closes the socket (with `reason` in an
    /// error and a close frame, if any) and stops; within `within` at most.
    pub async fn close(self, reason: Option<String>, within: Duration) {
        let Self { items, mut task } = self;
        let closed = tokio::time::timeout(within, async {
            let _ = items.send(Item::Close(reason)).await;
            drop(items);
            let _ = (&mut task).await;
        })
        .await;
        if closed.is_err() {
            task.abort();
        }
    }
}

/// What the outbox does next.
enum Next {
    Control(ServerMsg),
    Answered(Result<Option<i64>, IngestError>),
    Item(Option<Item>),
}

async fn run(st: AppState, robot_id: i64, mut socket: SplitSink<WebSocket, Message>, mut control: mpsc::Receiver<ServerMsg>, mut items: mpsc::Receiver<Item>) {
    let mut waiting: Option<Waiting> = None;
    loop {
        let next = tokio::select! {
            biased;
            Some(m) = control.recv() => Next::Control(m),
            r = async { (&mut waiting.as_mut().expect("guarded by the precondition").pending).await }, if waiting.is_some() => Next::Answered(r),
            i = items.recv(), if waiting.is_none() => Next::Item(i),
        };
        let msg = match next {
            Next::Control(m) => m,
            Next::Answered(r) => {
                let Waiting { trial_id, live, .. } = waiting.take().expect("answered");
                match r {
                    Ok(upto) => {
                        // Stored: the dashboards' live charts get every
                        // sample (not only the few-hertz status); with
                        // replicas, a dashboard may be on another one.
                        if let Some(samples) = live {
                            st.publish(LiveEvent::Samples { robot_id, trial_id, samples });
                        }
                        let Some(upto) = upto else { continue };
                        ServerMsg::Ack { trial_id, upto: upto as u64 }
                    }
                    Err(e) => ServerMsg::Error { message: crate::error::clip(&e.to_string()) },
                }
            }
            Next::Item(None) => return,
            Next::Item(Some(Item::Reply(m))) => m,
            Next::Item(Some(Item::Batch { trial_id, pending, live })) => {
                waiting = Some(Waiting { trial_id, pending, live });
                continue;
            }
            Next::Item(Some(Item::Flush(done))) => {
                let _ = done.send(());
                continue;
            }
            Next::Item(Some(Item::Close(reason))) => {
                if let Some(reason) = reason {
                    if send(&mut socket, &ServerMsg::Error { message: reason.clone() }).await {
                        let frame = CloseFrame { code: CLOSE_POLICY, reason: clip_close(&reason).into() };
                        let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(Some(frame)))).await;
                    }
                }
                return;
            }
        };
        if !send(&mut socket, &msg).await {
            return;
        }
    }
}

/// Writes one message; false if the socket failed or timed out.
async fn send(socket: &mut SplitSink<WebSocket, Message>, msg: &ServerMsg) -> bool {
    let Ok(text) = serde_json::to_string(msg) else { return true };
    matches!(tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Text(text.into()))).await, Ok(Ok(())))
}

/// A close frame's reason is at most 123 bytes.
fn clip_close(reason: &str) -> String {
    let mut end = reason.len().min(120);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    reason[..end].to_string()
}
