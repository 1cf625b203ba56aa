//! The agent link's writer: one task that commits every session's telemetry
//! batches and robot statuses together, one transaction per round (group
//! commit), instead of one SQLite write transaction per message.
//!
//! A session hands its batch to [`Ingest::store`] and waits for the
//! trial's new high-water mark, which it then acknowledges: an ack still
//! means "stored". The writer takes what is queued (up to [`MAX_ROUND_JOBS`]
//! jobs and [`MAX_ROUND_SAMPLES`] samples), writes it in one `BEGIN
//! IMMEDIATE` transaction, and answers every job of the round. Under load a
//! round carries hundreds of batches, so the per-transaction cost (the
//! lock, the WAL append and sync) is shared; at rest a round is one batch
//! and waits for nothing. Statuses are kept per robot, the latest wins.
//!
//! The queue is bounded ([`QUEUE`]): a session waits for room, so a flood
//! slows its agents through TCP instead of growing memory. A round that
//! fails answers each of its jobs with the error, and the agents resend
//! what was not acknowledged.

use crate::db::now;
use crate::lifecycle::{Event, TrialStatus};
use sqlx::SqlitePool;
use std::collections::HashMap;
use tokio::sync::{mpsc, oneshot};

/// Jobs waiting for the writer.
pub const QUEUE: usize = 4096;
/// Jobs committed in one round at most.
pub const MAX_ROUND_JOBS: usize = 1024;
/// Samples committed in one round at most (a round closes at the first job past it).
pub const MAX_ROUND_SAMPLES: usize = 20_000;
/// Rows per multi-row INSERT (4 parameters each, well under SQLite's limit).
const INSERT_ROWS: usize = 500;

/// One stored sample: seq, trial time, the record as JSON.
pub type Row = (i64, f64, String);

/// Why a batch was not stored.
#[derive(Debug, Clone, thiserror::Error)]
pub enum IngestError {
    #[error("trial {0} is not a trial of this robot")]
    NotThisRobot(i64),
    #[error("trial {trial_id} is {status} and sealed; samples after its end are refused")]
    Sealed { trial_id: i64, status: String },
    #[error("trial {trial_id} has an unknown status `{status}`")]
    UnknownStatus { trial_id: i64, status: String },
    #[error("storage unavailable: {0}")]
    Storage(String),
    #[error("the telemetry writer has stopped")]
    Stopped,
    #[error("{0}")]
    Transition(#[from] crate::lifecycle::TransitionError),
}

enum Job {
    Telemetry { robot_id: i64, trial_id: i64, rows: Vec<Row>, done: oneshot::Sender<Result<Option<i64>, IngestError>> },
    Status { robot_id: i64, status: String, at: f64 },
}

/// The handle sessions use; cheap to clone.
#[derive(Clone)]
pub struct Ingest {
    jobs: mpsc::Sender<Job>,
}

impl Ingest {
    /// Starts the writer on `pool` (inside a Tokio runtime).
    pub fn start(pool: SqlitePool) -> Self {
        let (jobs, rx) = mpsc::channel(QUEUE);
        tokio::spawn(writer(pool, rx));
        Self { jobs }
    }

    /// Stores a batch of `robot_id`'s trial, starts the trial if it was
    /// queued, and returns its high-water mark: every seq up to it is stored
    /// (None: no seq 0 yet). The trial is checked in the round's
    /// transaction: another robot's is refused; of a sealed one, a resend of
    /// what is stored is answered with the mark again and anything newer is
    /// refused.
    pub async fn store(&self, robot_id: i64, trial_id: i64, rows: Vec<Row>) -> Result<Option<i64>, IngestError> {
        let (done, answer) = oneshot::channel();
        self.jobs.send(Job::Telemetry { robot_id, trial_id, rows, done }).await.map_err(|_| IngestError::Stopped)?;
        answer.await.map_err(|_| IngestError::Stopped)?
    }

    /// Records a robot's latest live status (written with the next round).
    pub async fn status(&self, robot_id: i64, status: String) -> Result<(), IngestError> {
        self.jobs.send(Job::Status { robot_id, status, at: now() }).await.map_err(|_| IngestError::Stopped)
    }
}

async fn writer(pool: SqlitePool, mut rx: mpsc::Receiver<Job>) {
    while let Some(first) = rx.recv().await {
        let mut round = vec![first];
        let mut samples = round_samples(&round[0]);
        while round.len() < MAX_ROUND_JOBS && samples < MAX_ROUND_SAMPLES {
            match rx.try_recv() {
                Ok(j) => {
                    samples += round_samples(&j);
                    round.push(j);
                }
                Err(_) => break,
            }
        }
        let result = commit(&pool, &round).await;
        let mut i = 0;
        for job in round {
            if let Job::Telemetry { done, .. } = job {
                let _ = done.send(match &result {
                    Ok(answers) => answers[i].clone(),
                    Err(e) => Err(e.clone()),
                });
                i += 1;
            }
        }
    }
}

fn round_samples(j: &Job) -> usize {
    match j {
        Job::Telemetry { rows, .. } => rows.len(),
        Job::Status { .. } => 0,
    }
}

/// A trial as the writer checks it.
#[derive(Debug, Clone)]
struct TrialRow {
    robot_id: Option<i64>,
    status: String,
    high_water: Option<i64>,
    sealed: bool,
}

/// One round in one transaction: each telemetry job's answer, in order.
async fn commit(pool: &SqlitePool, round: &[Job]) -> Result<Vec<Result<Option<i64>, IngestError>>, IngestError> {
    let storage = |e: sqlx::Error| IngestError::Storage(e.to_string());
    let mut tx = pool.begin_with("BEGIN IMMEDIATE").await.map_err(storage)?;
    // Check every job's trial, once per trial.
    let mut trials: HashMap<i64, TrialRow> = HashMap::new();
    let mut verdicts: Vec<Result<bool, IngestError>> = Vec::new();
    for job in round {
        let Job::Telemetry { robot_id, trial_id, rows, .. } = job else { continue };
        if !trials.contains_key(trial_id) {
            let row: Option<(Option<i64>, String, Option<i64>, bool)> = sqlx::query_as("SELECT robot_id, status, high_water, sealed FROM trials WHERE id = ?")
                .bind(trial_id)
                .fetch_optional(&mut *tx)
                .await
                .map_err(storage)?;
            if let Some((robot_id, status, high_water, sealed)) = row {
                trials.insert(*trial_id, TrialRow { robot_id, status, high_water, sealed });
            }
        }
        // Ok(true): store it; Ok(false): a resend of a sealed trial's stored samples.
        verdicts.push(match trials.get(trial_id) {
            Some(t) if t.robot_id == Some(*robot_id) => {
                if t.sealed {
                    let hw = t.high_water.unwrap_or(-1);
                    if rows.iter().any(|r| r.0 > hw) {
                        Err(IngestError::Sealed { trial_id: *trial_id, status: t.status.clone() })
                    } else {
                        Ok(false)
                    }
                } else if TrialStatus::parse(&t.status).is_none() {
                    Err(IngestError::UnknownStatus { trial_id: *trial_id, status: t.status.clone() })
                } else {
                    Ok(true)
                }
            }
            _ => Err(IngestError::NotThisRobot(*trial_id)),
        });
    }
    let mut rows: Vec<(i64, &Row)> = Vec::new();
    let mut v = verdicts.iter();
    for job in round {
        if let Job::Telemetry { trial_id, rows: r, .. } = job {
            if matches!(v.next(), Some(Ok(true))) {
                rows.extend(r.iter().map(|x| (*trial_id, x)));
            }
        }
    }
    for chunk in rows.chunks(INSERT_ROWS) {
        let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new("INSERT OR IGNORE INTO telemetry (trial_id, seq, t, sample) ");
        q.push_values(chunk, |mut b, (trial_id, (seq, t, text))| {
            b.push_bind(*trial_id).push_bind(*seq).push_bind(*t).push_bind(text.as_str());
        });
        q.build().execute(&mut *tx).await.map_err(storage)?;
    }
    // Each trial stored to once: started if it was queued, its mark advanced.
    let mut marks: HashMap<i64, Option<i64>> = HashMap::new();
    let mut v = verdicts.iter();
    for job in round {
        let Job::Telemetry { trial_id, rows, .. } = job else { continue };
        if !matches!(v.next(), Some(Ok(true))) || marks.contains_key(trial_id) {
            continue;
        }
        let status = TrialStatus::parse(&trials[trial_id].status).expect("checked above");
        if status == TrialStatus::Queued && !rows.is_empty() {
            let next = status.apply(Event::Started)?;
            sqlx::query("UPDATE trials SET status = ?, started_at = COALESCE(started_at, ?) WHERE id = ? AND status = 'queued'")
                .bind(next.as_str())
                .bind(now())
                .bind(trial_id)
                .execute(&mut *tx)
                .await
                .map_err(storage)?;
        }
        marks.insert(*trial_id, advance_mark(&mut tx, *trial_id).await.map_err(storage)?);
    }
    // Statuses: the latest of each robot.
    let mut latest: HashMap<i64, (&str, f64)> = HashMap::new();
    for job in round {
        if let Job::Status { robot_id, status, at } = job {
            latest.insert(*robot_id, (status, *at));
        }
    }
    for (robot_id, (status, at)) in latest {
        sqlx::query("UPDATE robots SET last_seen = ?, status = ? WHERE id = ?")
            .bind(at)
            .bind(status)
            .bind(robot_id)
            .execute(&mut *tx)
            .await
            .map_err(storage)?;
    }
    tx.commit().await.map_err(storage)?;
    let mut answers = Vec::with_capacity(verdicts.len());
    let mut v = verdicts.into_iter();
    for job in round {
        if let Job::Telemetry { trial_id, .. } = job {
            answers.push(match v.next().expect("one verdict per job") {
                Ok(true) => Ok(marks.get(trial_id).copied().flatten()),
                Ok(false) => Ok(trials[trial_id].high_water),
                Err(e) => Err(e),
            });
        }
    }
    Ok(answers)
}

/// Advances a trial's high-water mark from where it was over the contiguous
/// seqs stored after it: O(new samples), not a scan of the trial.
async fn advance_mark(tx: &mut sqlx::SqliteConnection, trial_id: i64) -> Result<Option<i64>, sqlx::Error> {
    let (hw,): (Option<i64>,) = sqlx::query_as("SELECT high_water FROM trials WHERE id = ?").bind(trial_id).fetch_one(&mut *tx).await?;
    let mut mark = hw.unwrap_or(-1);
    loop {
        let next: Vec<(i64,)> = sqlx::query_as("SELECT seq FROM telemetry WHERE trial_id = ? AND seq > ? ORDER BY seq LIMIT 1000")
            .bind(trial_id)
            .bind(mark)
            .fetch_all(&mut *tx)
            .await?;
        for (s,) in &next {
            if *s != mark + 1 {
                break;
            }
            mark = *s;
        }
        // Go on only when this whole page was contiguous and there may be more.
        if next.len() < 1000 || next.last().is_some_and(|&(l,)| l != mark) {
            break;
        }
    }
    if Some(mark) != hw && mark >= 0 {
        sqlx::query("UPDATE trials SET high_water = ? WHERE id = ?").bind(mark).bind(trial_id).execute(&mut *tx).await?;
    }
    Ok((mark >= 0).then_some(mark))
}
