//! A link session's outbox: the one task that writes to the agent's
//! socket, in order, the replies (errors, an end report's acks), the acks
//! of the telemetry batches the writer has not yet committed, and at the
//! end the close frame; control messages (e-stop, commands) go first.
//!
//! A session hands each telemetry batch to [`crate::store::ingest`] and goes on
//! reading its agent's next message; the outbox waits for the commits in
//! the order the batches came and sends each `ack` (or `error`) then. So
//! one agent's batches can share a round with each other, not only with
//! other agents': a session's throughput is not one batch per commit, and a
//! 25 Hz agent keeps up even when a round takes longer than 40 ms. The
//! commit wakes this task, which writes the ack itself: one task wake-up
//! per ack, where a separate acknowledger handing acks to a socket writer
//! took two. An ack is cumulative, so one answers every batch of its
//! trial that is stored by the time it is written ([`answered`]): batches
//! that shared a round got an ack each before, all with the same `upto`.
//!
//! At most [`QUEUE`] items per session wait; the next one waits for room,
//! so an agent that outruns the writer, or does not read, is slowed through
//! TCP. [`Outbox::flush`] waits until everything before it is answered: a
//! trial's end report is checked against what is stored, so it is handled
//! only after the telemetry sent before it. A frame that is not written
//! within [`SEND_TIMEOUT`] ends the outbox, and the session with it.
//!
//! The socket's writing half is shared ([`Sink`]): an e-stop is written
//! to it by the API task that took the request
//! ([`crate::http::socket::write_now`]), between
//! two of the outbox's frames, instead of waiting for this task to be
//! scheduled among a flood of sessions on the same workers.

use crate::http::socket::Sink;
use crate::live_event::{LiveEvent, LiveSample};
use crate::state::AppState;
use crate::store::ingest::{IngestError, Pending};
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
/// How long an agent waits before it resends a batch the writer could not
/// store ([`ServerMsg::Retry`]) [ms].
pub const RETRY_AFTER_MS: u64 = 1000;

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
    /// A batch answered already, taken ahead of its turn ([`take_answered`]).
    Answered {
        trial_id: i64,
        live: Option<Vec<LiveSample>>,
        result: Result<Option<i64>, IngestError>,
    },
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
    /// the robot's control channel ([`crate::state::AgentLink`]).
    pub fn start(st: AppState, robot_id: i64, socket: Sink, control: mpsc::Receiver<ServerMsg>) -> Self {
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

async fn run(st: AppState, robot_id: i64, socket: Sink, mut control: mpsc::Receiver<ServerMsg>, mut items: mpsc::Receiver<Item>) {
    let mut waiting: Option<Waiting> = None;
    // The next item, when it was taken from the queue to see whether an
    // ack answers it too ([`take_answered`]).
    let mut ahead: Option<Item> = None;
    loop {
        let next = tokio::select! {
            biased;
            Some(m) = control.recv() => Next::Control(m),
            r = async { (&mut waiting.as_mut().expect("guarded by the precondition").pending).await }, if waiting.is_some() => Next::Answered(r),
            i = async { match ahead.take() { Some(i) => Some(i), None => items.recv().await } }, if waiting.is_none() => Next::Item(i),
        };
        let msg = match next {
            Next::Control(m) => m,
            Next::Answered(result) => {
                let Waiting { trial_id, live, .. } = waiting.take().expect("answered");
                match answered(&st, robot_id, trial_id, live, result, &mut items, &mut ahead) {
                    Some(m) => m,
                    None => continue,
                }
            }
            Next::Item(Some(Item::Answered { trial_id, live, result })) => match answered(&st, robot_id, trial_id, live, result, &mut items, &mut ahead) {
                Some(m) => m,
                None => continue,
            },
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
                    let mut socket = socket.lock().await;
                    if send(&mut socket, &ServerMsg::Error { message: reason.clone() }).await {
                        let frame = CloseFrame { code: CLOSE_POLICY, reason: clip_close(&reason).into() };
                        let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(Some(frame)))).await;
                    }
                }
                return;
            }
        };
        if !send(&mut *socket.lock().await, &msg).await {
            return;
        }
    }
}

/// What a batch's answer sends: its `ack` (nothing before the trial's seq
/// 0 is stored) or the error. Stored, its live samples are published: the
/// dashboards' live charts get every sample (not only the few-hertz
/// status), and with replicas a dashboard may be on another one.
///
/// An ack is cumulative (every seq up to `upto` is stored), so it also
/// answers the next batches of the same trial that are stored already
/// ([`take_answered`]): batches that shared a round, or whose rounds
/// committed while this session was behind, get one ack, not one each.
/// The more the writer lags, the more acks that saves, where one each
/// added the lag's work to it.
fn answered(
    st: &AppState,
    robot_id: i64,
    trial_id: i64,
    mut live: Option<Vec<LiveSample>>,
    result: Result<Option<i64>, IngestError>,
    items: &mut mpsc::Receiver<Item>,
    ahead: &mut Option<Item>,
) -> Option<ServerMsg> {
    let mut upto = match result {
        Ok(upto) => upto,
        Err(e) if e.retryable() => return Some(ServerMsg::Retry { trial_id, after_ms: RETRY_AFTER_MS, message: crate::error::clip(&e.to_string()) }),
        Err(e) => return Some(ServerMsg::Error { message: crate::error::clip(&e.to_string()) }),
    };
    loop {
        if let Some(samples) = live.take() {
            st.publish(LiveEvent::Samples { robot_id, trial_id, samples });
        }
        let mark = upto?;
        match take_answered(items, ahead, trial_id) {
            Some((more, next)) => {
                live = more;
                upto = Some(next.max(mark));
            }
            None => return Some(ServerMsg::Ack { trial_id, upto: mark as u64 }),
        }
    }
}

/// The next item if it is a batch of `trial_id` stored already: its live
/// samples and mark. Anything else it leaves `ahead`, answered or not, to
/// be handled in its turn.
fn take_answered(items: &mut mpsc::Receiver<Item>, ahead: &mut Option<Item>, trial_id: i64) -> Option<(Option<Vec<LiveSample>>, i64)> {
    let item = match ahead.take() {
        Some(i) => i,
        None => items.try_recv().ok()?,
    };
    match item {
        Item::Batch { trial_id: t, mut pending, live } if t == trial_id => match pending.ready() {
            Some(Ok(Some(upto))) => return Some((live, upto)),
            Some(result) => *ahead = Some(Item::Answered { trial_id: t, live, result }),
            None => *ahead = Some(Item::Batch { trial_id: t, pending, live }),
        },
        other => *ahead = Some(other),
    }
    None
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
