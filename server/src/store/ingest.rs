//! The agent link's writer: one task that commits every session's telemetry
//! batches and robot statuses together, one transaction per round (group
//! commit), instead of one SQLite write transaction per message.
//!
//! A session hands its batch to [`Ingest::submit`] and gets the trial's
//! new high-water mark once the round is committed, which it then
//! acknowledges: an ack still means "stored". The writer takes what is queued (up to [`MAX_ROUND_JOBS`]
//! jobs and [`MAX_ROUND_SAMPLES`] samples), writes it in one `BEGIN
//! IMMEDIATE` transaction, and answers every job of the round. Under load a
//! round carries hundreds of batches, so the per-transaction cost (the
//! lock, the WAL append and sync) is shared; at rest a round is one batch
//! and waits for nothing. Statuses are kept per robot, the latest wins,
//! and a robot's is written at most once per [`STATUS_WRITE_PERIOD`]
//! ([`Statuses`]): an agent sends its live status at 4 Hz, watchers get
//! every one as a live event, and the stored copy (`GET /robots`) is at
//! most that period old.
//!
//! The writer runs on its own thread ([`Ingest::start`]), and a session
//! does not wait for its batch's commit before it reads the next one
//! (the link's outbox), so one agent's batches can share a round.
//!
//! The queue is bounded ([`QUEUE`]): a session waits for room, so a flood
//! slows its agents through TCP instead of growing memory. A round that
//! fails answers each of its jobs with the error, and the agents resend
//! what was not acknowledged.

use crate::store::db::Pool;
use crate::store::db::{now, pg_array, placeholders, Backend};
use crate::store::telemetry::rows::{self, NewRow, TailIndexing};
use crate::trials::lifecycle::{Event, TrialStatus};
use std::collections::{HashMap, HashSet};
use tokio::sync::{mpsc, oneshot};

/// Jobs waiting for the writer.
pub const QUEUE: usize = 4096;
/// Jobs committed in one round at most.
pub const MAX_ROUND_JOBS: usize = 4096;
/// Samples committed in one round at most (a round closes at the first job past it).
pub const MAX_ROUND_SAMPLES: usize = 20_000;

/// How often a robot's live status is written at most [s]. Each write
/// rewrites the robot's row's page; at 1000 agents sending 4 Hz statuses,
/// writing each robot's at most once a second takes 5–41 ms off the ingest
/// benchmark's rt 1000 ack p99 (docs/ingest.md).
pub const STATUS_WRITE_PERIOD: std::time::Duration = std::time::Duration::from_secs(1);

/// One stored sample: seq, trial time, the record's row ([`crate::store::telemetry::row`]).
pub type Row = (i64, f64, Vec<u8>);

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
    Transition(#[from] crate::trials::lifecycle::TransitionError),
}

impl IngestError {
    /// Whether the same batch may be stored if sent again later: the
    /// database failed, not the batch.
    pub fn retryable(&self) -> bool {
        matches!(self, IngestError::Storage(_) | IngestError::Stopped)
    }
}

impl From<sqlx::Error> for IngestError {
    fn from(e: sqlx::Error) -> Self {
        IngestError::Storage(e.to_string())
    }
}

enum Job {
    Telemetry { robot_id: i64, trial_id: i64, rows: Vec<Row>, done: oneshot::Sender<Result<Option<i64>, IngestError>>, submitted: std::time::Instant },
    Status { robot_id: i64, status: String, at: f64 },
}

/// A submitted batch's answer: the trial's high-water mark once committed.
pub struct Pending(oneshot::Receiver<Result<Option<i64>, IngestError>>);

impl Pending {
    /// Waits for the round that holds the batch to commit.
    pub async fn answer(self) -> Result<Option<i64>, IngestError> {
        self.await
    }

    /// The answer if the round has committed, without waiting (None: not yet).
    pub fn ready(&mut self) -> Option<Result<Option<i64>, IngestError>> {
        match self.0.try_recv() {
            Ok(r) => Some(r),
            Err(oneshot::error::TryRecvError::Empty) => None,
            Err(oneshot::error::TryRecvError::Closed) => Some(Err(IngestError::Stopped)),
        }
    }
}

/// Waiting by reference (the link's outbox waits for one batch at a time
/// while it serves other messages).
impl std::future::Future for Pending {
    type Output = Result<Option<i64>, IngestError>;
    fn poll(mut self: std::pin::Pin<&mut Self>, cx: &mut std::task::Context<'_>) -> std::task::Poll<Self::Output> {
        std::pin::Pin::new(&mut self.0).poll(cx).map(|r| r.unwrap_or(Err(IngestError::Stopped)))
    }
}

/// The handle sessions use; cheap to clone.
#[derive(Clone)]
pub struct Ingest {
    jobs: mpsc::Sender<Job>,
    /// The last round's error while rounds fail (a database that is down,
    /// locked or out of space); none once one commits.
    fault: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

impl Ingest {
    /// Starts the writer on `pool`, on a thread of its own with its own
    /// (single-threaded) runtime: under load the async workers run a
    /// thousand sessions, and a round awaits its database a dozen times, so
    /// on a shared worker it would queue behind them at every await.
    /// Its faults and recoveries go to the dashboards on `live`.
    pub fn start(pool: Pool, live: tokio::sync::broadcast::Sender<crate::live_event::LiveEvent>) -> Self {
        let (jobs, rx) = mpsc::channel(QUEUE);
        let fault = std::sync::Arc::<std::sync::Mutex<Option<String>>>::default();
        let f = fault.clone();
        std::thread::Builder::new()
            .name("aros-ingest".into())
            .spawn(move || {
                // The data plane: below the API's threads (see `crate::priority`).
                crate::priority::lower_this_thread(crate::priority::data_plane_nice());
                let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("the writer's runtime");
                rt.block_on(writer(pool, rx, f, live));
            })
            .expect("the writer's thread");
        Self { jobs, fault }
    }

    /// Jobs waiting for the writer now.
    pub fn queued(&self) -> usize {
        QUEUE - self.jobs.capacity()
    }

    /// The writer's last error while its rounds fail.
    pub fn fault(&self) -> Option<String> {
        self.fault.lock().expect("fault lock").clone()
    }

    /// Queues a batch of `robot_id`'s trial (waiting only for room in the
    /// queue) and returns its answer to come, so a session can read its
    /// agent's next message while this one is committed; answers come in
    /// the order of submission. Once committed, the trial is started if it
    /// was queued, and the answer is its high-water mark: every seq up to
    /// it is stored (None: no seq 0 yet). The trial is checked in the
    /// round's transaction: another robot's is refused; of a sealed one, a
    /// resend of what is stored is answered with the mark again and
    /// anything newer is refused.
    pub async fn submit(&self, robot_id: i64, trial_id: i64, rows: Vec<Row>) -> Result<Pending, IngestError> {
        let (done, answer) = oneshot::channel();
        self.jobs.send(Job::Telemetry { robot_id, trial_id, rows, done, submitted: std::time::Instant::now() }).await.map_err(|_| IngestError::Stopped)?;
        Ok(Pending(answer))
    }

    /// Records a robot's latest live status (written with the next round).
    pub async fn status(&self, robot_id: i64, status: String) -> Result<(), IngestError> {
        self.jobs.send(Job::Status { robot_id, status, at: now() }).await.map_err(|_| IngestError::Stopped)
    }
}

/// Robots' latest statuses, written at most once per
/// [`STATUS_WRITE_PERIOD`] each: a status that comes sooner waits (and is
/// replaced by a newer one), and is written once its robot's period is up.
#[derive(Default)]
struct Statuses {
    /// Not written yet: robot → (status, when it came).
    pending: HashMap<i64, (String, f64)>,
    /// When each robot's status was last written.
    written: HashMap<i64, std::time::Instant>,
}

impl Statuses {
    fn offer(&mut self, robot_id: i64, status: String, at: f64) {
        self.pending.insert(robot_id, (status, at));
    }

    /// How long until the first pending status is due (None: none pending).
    fn next_due(&self, now: std::time::Instant) -> Option<std::time::Duration> {
        self.pending.keys().map(|r| self.written.get(r).map_or(std::time::Duration::ZERO, |w| STATUS_WRITE_PERIOD.saturating_sub(now - *w))).min()
    }

    /// Takes the pending statuses that are due.
    fn take_due(&mut self, now: std::time::Instant) -> Vec<(i64, (String, f64))> {
        let due: Vec<i64> = self.pending.keys().copied().filter(|r| self.written.get(r).is_none_or(|w| now - *w >= STATUS_WRITE_PERIOD)).collect();
        due.into_iter().filter_map(|r| self.pending.remove(&r).map(|s| (r, s))).collect()
    }

    /// Records a round's outcome: written, or back to pending (unless a newer one came).
    fn settle(&mut self, taken: Vec<(i64, (String, f64))>, written: bool, now: std::time::Instant) {
        for (r, s) in taken {
            if written {
                self.written.insert(r, now);
            } else {
                self.pending.entry(r).or_insert(s);
            }
        }
    }
}

async fn writer(
    pool: Pool,
    mut rx: mpsc::Receiver<Job>,
    fault: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    live: tokio::sync::broadcast::Sender<crate::live_event::LiveEvent>,
) {
    let mut since = std::time::Instant::now();
    let mut indexing: Option<TailIndexing> = None;
    // The indexing's read of the tail, on a task (and a connection) of its own.
    let mut reading: Option<tokio::task::JoinHandle<Result<Option<TailIndexing>, sqlx::Error>>> = None;
    let mut statuses = Statuses::default();
    let mut clear = Clear::default();
    let mut held = Held::default();
    loop {
        // SQLite's tail of rows gets its index about once a period (see
        // `crate::store::telemetry::rows`): its keys are read beside the rounds,
        // then indexed a part between two rounds, idle or not; statuses
        // that wait are written once due, idle or not.
        let wait = match (&indexing, &reading) {
            (Some(_), _) => std::time::Duration::ZERO,
            (None, Some(_)) => rows::INDEX_PERIOD,
            (None, None) => rows::INDEX_PERIOD.saturating_sub(since.elapsed()),
        };
        let wait = statuses.next_due(std::time::Instant::now()).map_or(wait, |d| wait.min(d));
        // Biased: a waiting job goes first, so parts run between rounds.
        let first = tokio::select! {
            biased;
            j = rx.recv() => match j {
                Some(j) => Some(j),
                None => return,
            },
            read = async { reading.as_mut().expect("guarded by the precondition").await }, if reading.is_some() => {
                reading = None;
                indexing = read.map_err(|e| sqlx::Error::Io(e.into())).and_then(|r| r).unwrap_or_else(|e| {
                    tracing::warn!(error = %e, "indexing telemetry failed");
                    None
                });
                None
            }
            _ = tokio::time::sleep(wait) => None,
        };
        if indexing.is_none() && reading.is_none() && since.elapsed() >= rows::INDEX_PERIOD {
            since = std::time::Instant::now();
            let pool = pool.clone();
            reading = Some(tokio::spawn(async move { TailIndexing::start(&mut *pool.acquire().await?).await }));
        }
        if let Some(ix) = indexing.as_mut() {
            match held.run(&pool, async |conn| index_step(conn, ix).await).await {
                Ok(false) => {}
                Ok(true) => indexing = None,
                Err(e) => {
                    tracing::warn!(error = %e, "indexing telemetry failed");
                    indexing = None;
                }
            }
        }
        let mut round: Vec<Job> = first.into_iter().collect();
        let mut samples = round.first().map_or(0, round_samples);
        while !round.is_empty() && round.len() < MAX_ROUND_JOBS && samples < MAX_ROUND_SAMPLES {
            match rx.try_recv() {
                Ok(j) => {
                    samples += round_samples(&j);
                    round.push(j);
                }
                Err(_) => break,
            }
        }
        let round: Vec<Job> = round
            .into_iter()
            .filter_map(|j| match j {
                Job::Status { robot_id, status, at } => {
                    statuses.offer(robot_id, status, at);
                    None
                }
                j => Some(j),
            })
            .collect();
        let now = std::time::Instant::now();
        let due = statuses.take_due(now);
        if round.is_empty() && due.is_empty() {
            continue;
        }
        let began = std::time::Instant::now();
        let result = held.run(&pool, async |conn| commit(conn, &round, &due, &mut clear).await).await;
        metrics::histogram!(crate::monitoring::INGEST_COMMIT).record(began.elapsed().as_secs_f64());
        statuses.settle(due, result.is_ok(), now);
        let now_fault = result.as_ref().err().map(|e| e.to_string());
        let was = std::mem::replace(&mut *fault.lock().expect("fault lock"), now_fault.clone());
        if was.is_some() != now_fault.is_some() {
            // A full disk, a lost database: the dashboards are told, and
            // told again when a round commits (the agents resend meanwhile).
            let part = crate::live_event::StoragePart::Telemetry;
            let _ = live.send(crate::live_event::LiveEvent::Storage { part, fault: now_fault, pending_latches: 0 });
        }
        // Answered last to first: a session waits for its earliest batch
        // of the round, and by the time that answer wakes it, its later
        // ones are answered too, so that one ack covers them all
        // (the link's outbox); in order, a session woken on the other core
        // raced the rest of this loop and sent one ack each.
        let dones: Vec<_> = round
            .into_iter()
            .filter_map(|j| if let Job::Telemetry { done, submitted, rows, .. } = j { Some((done, submitted, rows.len())) } else { None })
            .collect();
        if result.is_ok() {
            metrics::counter!(crate::monitoring::INGEST_BATCHES).increment(dones.len() as u64);
            metrics::counter!(crate::monitoring::INGEST_SAMPLES).increment(dones.iter().map(|d| d.2 as u64).sum());
        }
        let ack = metrics::histogram!(crate::monitoring::INGEST_ACK);
        for (i, (done, submitted, _)) in dones.into_iter().enumerate().rev() {
            ack.record(submitted.elapsed().as_secs_f64());
            let _ = done.send(match &result {
                Ok(answers) => answers[i].clone(),
                Err(e) => Err(e.clone()),
            });
        }
    }
}

/// The writer's connection to the database, held from round to round: the
/// pool checks a connection before it hands it out (on PostgreSQL a round
/// trip), which a round would pay each time. A round that fails closes it
/// (the database may have restarted); the next one acquires another.
#[derive(Default)]
struct Held(Option<sqlx::pool::PoolConnection<sqlx::Any>>);

impl Held {
    /// Runs `work` on the held connection (acquired if there is none).
    async fn run<T, E: From<sqlx::Error>>(&mut self, pool: &Pool, work: impl AsyncFnOnce(&mut crate::store::db::Conn) -> Result<T, E>) -> Result<T, E> {
        let conn = match &mut self.0 {
            Some(c) => c,
            None => self.0.insert(pool.acquire().await?),
        };
        let result = work(conn).await;
        if result.is_err() {
            if let Some(mut c) = self.0.take() {
                c.close_on_drop();
            }
        }
        result
    }
}

/// One part of an indexing in a write transaction of its own; true when done.
async fn index_step(conn: &mut crate::store::db::Conn, ix: &mut TailIndexing) -> Result<bool, sqlx::Error> {
    let mut tx = crate::store::db::begin_write_on(conn).await?;
    let (done, _) = ix.step(&mut tx).await?;
    tx.commit().await?;
    Ok(done)
}

fn round_samples(j: &Job) -> usize {
    match j {
        Job::Telemetry { rows, .. } => rows.len(),
        Job::Status { .. } => 0,
    }
}

/// The trials this writer knows to have no row stored past their mark:
/// its own last commit of each stored only rows that continued the mark.
/// A round looks up the first row ahead of a gap ([`rows::first_after_sql`])
/// only for the others: that lookup is about 40 % of the round's lookup
/// of its trials at 1000 agents (the ingest benchmark, docs/ingest.md).
/// Only this writer stores SQLite's rows, so there the set is exact. On
/// PostgreSQL another replica's writer may store a trial's rows meanwhile
/// (its agent moved there): this writer's chain then runs over them, the
/// insert of new rows falls back to the one under the key
/// ([`rows::insert_new`]), which skips them, and the mark stops at the round's
/// last row where the rows stored past it could have taken it further,
/// a mark lower than it could be, never one over a missing row; the
/// agent resends past it and the mark moves on.
#[derive(Debug, Default)]
struct Clear(HashSet<i64>);

impl Clear {
    /// Trials kept at most; past it the set starts again (a trial's first
    /// round after that looks its rows up once more).
    const MAX: usize = 1 << 16;

    fn holds(&self, trial_id: i64) -> bool {
        self.0.contains(&trial_id)
    }

    /// Forgets a round's trials until it commits: a round that fails, or
    /// whose commit's outcome is unknown, leaves them to be looked up.
    fn forget(&mut self, round: &[i64]) {
        for id in round {
            self.0.remove(id);
        }
    }

    /// After a commit, the round's trials that are clear: what each stored
    /// continued its mark, and it had no row ahead before.
    fn add(&mut self, clear: impl IntoIterator<Item = i64>) {
        if self.0.len() >= Self::MAX {
            self.0.clear();
        }
        self.0.extend(clear);
    }
}

/// A trial as the writer checks it.
#[derive(Debug, Clone)]
struct TrialRow {
    robot_id: Option<i64>,
    status: String,
    high_water: Option<i64>,
    sealed: bool,
    /// The first seq stored past the mark (a row that came ahead of a gap).
    first_ahead: Option<i64>,
}

/// `id, robot_id, status, high_water, sealed, first_ahead` of a trial.
type TrialColumns = (i64, Option<i64>, String, Option<i64>, i64, Option<i64>);

/// The round's trials, `known` ([`Clear`]) and `unknown`, with each
/// unknown one's first row stored ahead of its mark (None for the known):
/// [`LIST`] trials per statement on SQLite, all in one on PostgreSQL (two
/// array parameters, [`pg_array`]: the ids, and whether to look ahead).
/// Each statement returns them as one row, a JSON array: SQLite's
/// connection runs on a thread of its own and hands every row of a result
/// over to the caller one at a time, so a thousand trials as rows cost a
/// thousand thread hand-overs (the ingest benchmark, docs/ingest.md).
async fn trials_of(tx: &mut crate::store::db::Conn, known: &[i64], unknown: &[i64]) -> Result<HashMap<i64, TrialRow>, sqlx::Error> {
    let backend = Backend::of_conn(tx);
    let (agg, array) = match backend {
        Backend::Sqlite => ("json_group_array", "json_array"),
        Backend::Postgres => ("json_agg", "json_build_array"),
    };
    let first = rows::first_after_sql(backend, "t.id", "COALESCE(m.high_water, -1)");
    let select = |first: &str| format!("SELECT CAST({agg}({array}(t.id, t.robot_id, t.status, m.high_water, t.sealed, {first})) AS TEXT)");
    let mut statements = Vec::new();
    match backend {
        // An `IN` list per chunk, the known ones' without the look ahead.
        Backend::Sqlite => {
            for (ids, first) in [(known, "NULL"), (unknown, first.as_str())] {
                for chunk in ids.chunks(LIST) {
                    let sql = format!(
                        "{} FROM trials t LEFT JOIN trial_marks m ON m.trial_id = t.id WHERE t.id IN ({})",
                        select(first),
                        placeholders(backend, 1, chunk.len(), 1).replace(['(', ')'], "")
                    );
                    statements.push(chunk.iter().fold(sqlx::query_scalar::<_, Option<String>>(sqlx::AssertSqlSafe(sql)), |q, id| q.bind(*id)));
                }
            }
        }
        // Joined to the arrays' rows: `t.id = ANY($1::text::int8[])`
        // would read the literal again for each trial it scans.
        Backend::Postgres if !known.is_empty() || !unknown.is_empty() => statements.push(
            sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                "{} FROM unnest($1::text::int8[], $2::text::int4[]) AS q(id, ahead) JOIN trials t ON t.id = q.id LEFT JOIN trial_marks m ON m.trial_id = t.id",
                select(&format!("CASE WHEN q.ahead = 1 THEN {first} END"))
            )))
            .bind(pg_array(known.iter().chain(unknown)))
            .bind(pg_array(known.iter().map(|_| 0).chain(unknown.iter().map(|_| 1)))),
        ),
        Backend::Postgres => {}
    }
    let mut trials = HashMap::with_capacity(known.len() + unknown.len());
    for q in statements {
        let Some(json) = q.fetch_one(&mut *tx).await? else { continue };
        let rows: Vec<TrialColumns> = serde_json::from_str(&json).map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
        for (id, robot_id, status, high_water, sealed, first_ahead) in rows {
            trials.insert(id, TrialRow { robot_id, status, high_water, sealed: sealed != 0, first_ahead });
        }
    }
    Ok(trials)
}

/// Entries per `VALUES` list or `IN (…)` list (two parameters each at most).
const LIST: usize = 500;

/// One round in one transaction: each telemetry job's answer, in order.
/// A handful of statements whatever the number of agents (SQLite runs each
/// statement on its connection's thread, so a statement per trial would
/// cost a thread hop each): the round's trials, each with the first row it
/// has stored ahead of its mark, in one `SELECT … IN` ([`trials_of`]), the
/// samples in multi-row inserts ([`rows`]: on SQLite, appended to the log
/// or indexed at once), the new high-water marks computed from the round's
/// seqs, then one upsert of the marks (into the narrow `trial_marks`, so a
/// round writes a few pages for them, not every active trial's row), one
/// `UPDATE` for the queued trials that start ([`start_trials`]) and one
/// `UPDATE … FROM` for the statuses.
async fn commit(
    conn: &mut crate::store::db::Conn,
    round: &[Job],
    statuses: &[(i64, (String, f64))],
    clear: &mut Clear,
) -> Result<Vec<Result<Option<i64>, IngestError>>, IngestError> {
    let storage = IngestError::from;
    let backend = Backend::of_conn(conn);
    let mut tx = crate::store::db::begin_write_on(conn).await.map_err(storage)?;
    // The round's trials.
    let mut ids: Vec<i64> = round.iter().filter_map(|j| if let Job::Telemetry { trial_id, .. } = j { Some(*trial_id) } else { None }).collect();
    ids.sort_unstable();
    ids.dedup();
    let (known, unknown): (Vec<i64>, Vec<i64>) = ids.iter().copied().partition(|id| clear.holds(*id));
    clear.forget(&ids);
    let trials = trials_of(&mut tx, &known, &unknown).await.map_err(storage)?;
    // Each job's verdict. Ok(true): store it; Ok(false): a resend of a
    // sealed trial's stored samples.
    let verdicts: Vec<Result<bool, IngestError>> = round
        .iter()
        .filter_map(|job| {
            let Job::Telemetry { robot_id, trial_id, rows, .. } = job else { return None };
            Some(match trials.get(trial_id) {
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
            })
        })
        .collect();
    let stored = || round.iter().filter(|j| matches!(j, Job::Telemetry { .. })).zip(&verdicts).filter(|(_, v)| matches!(v, Ok(true))).map(|(j, _)| j);
    // Each trial's rows past its mark, once each, in seq order: the chain
    // that continues the mark cannot be stored yet; what comes after a gap
    // may be (a resend), and is checked. At or below the mark: stored.
    let mut by_trial: HashMap<i64, Vec<&Row>> = HashMap::new();
    for job in stored() {
        if let Job::Telemetry { trial_id, rows, .. } = job {
            by_trial.entry(*trial_id).or_default().extend(rows.iter());
        }
    }
    let mut chains: Vec<NewRow<'_>> = Vec::new();
    let mut ahead: Vec<NewRow<'_>> = Vec::new();
    let mut marks: HashMap<i64, i64> = HashMap::with_capacity(by_trial.len());
    // Rows stored earlier ahead of a gap: where each trial's are, if any.
    let stored_ahead: HashMap<i64, i64> = by_trial.keys().filter_map(|t| trials[t].first_ahead.map(|f| (*t, f))).collect();
    for (&trial_id, rows) in by_trial.iter_mut() {
        rows.sort_by_key(|r| r.0);
        rows.dedup_by_key(|r| r.0);
        let mut mark = trials[&trial_id].high_water.unwrap_or(-1);
        let stored_upto = mark;
        let first_ahead = stored_ahead.get(&trial_id).copied().unwrap_or(i64::MAX);
        for r in rows.iter().filter(|r| r.0 > stored_upto) {
            let row = (trial_id, r.0, r.1, r.2.as_slice());
            // Sorted: once a seq skips, every later one is past the gap;
            // the chain also stops where rows stored earlier begin.
            if r.0 == mark + 1 && r.0 < first_ahead {
                mark = r.0;
                chains.push(row);
            } else {
                ahead.push(row);
            }
        }
        marks.insert(trial_id, mark);
    }
    let appended = rows::insert_new(&mut tx, &chains, by_trial.len()).await.map_err(storage)?;
    let appended = appended.then(rows::insert_checked(&mut tx, &ahead).await.map_err(storage)?);
    appended.settle(&mut tx).await.map_err(storage)?;
    // A mark that reached the rows stored earlier goes on over them (and
    // over this round's rows that follow them).
    for (&trial_id, &first) in &stored_ahead {
        if marks.get(&trial_id) == Some(&(first - 1)) {
            let m = advance_mark(&mut tx, trial_id, first - 1).await.map_err(storage)?;
            marks.insert(trial_id, m);
        }
    }
    let changed: Vec<(i64, i64)> = marks.iter().filter(|(t, m)| **m >= 0 && trials[*t].high_water != Some(**m)).map(|(&t, &m)| (t, m)).collect();
    set_marks(&mut tx, &changed).await.map_err(storage)?;
    // Queued trials that got their first samples start, in one statement
    // (per chunk on SQLite): at a fleet's start every trial of the round is
    // queued, and a statement each was a round trip each.
    let mut starting: Vec<i64> = Vec::new();
    for job in stored() {
        let Job::Telemetry { trial_id, rows, .. } = job else { continue };
        let status = TrialStatus::parse(&trials[trial_id].status).expect("checked above");
        if status == TrialStatus::Queued && !rows.is_empty() {
            starting.push(*trial_id);
        }
    }
    starting.sort_unstable();
    starting.dedup();
    start_trials(&mut tx, &starting).await?;
    // Statuses that are due, in one statement per chunk.
    for chunk in statuses.chunks(LIST) {
        let sql = format!(
            "WITH s(id, at, status) AS (VALUES {}) UPDATE robots SET last_seen = s.at, status = s.status FROM s WHERE robots.id = s.id",
            placeholders(backend, 1, chunk.len(), 3)
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for (id, (status, at)) in chunk {
            q = q.bind(*id).bind(*at).bind(status.as_str());
        }
        q.execute(&mut *tx).await.map_err(storage)?;
    }
    tx.commit().await.map_err(storage)?;
    let went_ahead: HashSet<i64> = ahead.iter().map(|r| r.0).collect();
    clear.add(by_trial.keys().copied().filter(|t| trials[t].first_ahead.is_none() && !went_ahead.contains(t)));
    let mut v = verdicts.into_iter();
    Ok(round
        .iter()
        .filter_map(|job| {
            let Job::Telemetry { trial_id, .. } = job else { return None };
            Some(match v.next().expect("one verdict per job") {
                Ok(true) => {
                    let m = marks.get(trial_id).copied().or(trials[trial_id].high_water).unwrap_or(-1);
                    Ok((m >= 0).then_some(m))
                }
                Ok(false) => Ok(trials[trial_id].high_water),
                Err(e) => Err(e),
            })
        })
        .collect())
}

/// Starts queued trials (`queued` → `running`, [`TrialStatus::apply`]),
/// stamping `started_at` unless it is set: one statement joined to an
/// array on PostgreSQL, one per [`LIST`] trials on SQLite. A trial no
/// longer queued (another replica started it) is left as it is.
async fn start_trials(tx: &mut crate::store::db::Conn, ids: &[i64]) -> Result<(), IngestError> {
    if ids.is_empty() {
        return Ok(());
    }
    let next = TrialStatus::Queued.apply(Event::Started)?;
    let at = now();
    let backend = Backend::of_conn(tx);
    if backend == Backend::Postgres {
        sqlx::query(
            "UPDATE trials t SET status = $1, started_at = COALESCE(t.started_at, $2) FROM unnest($3::text::int8[]) AS q(id) \
             WHERE t.id = q.id AND t.status = 'queued'",
        )
        .bind(next.as_str())
        .bind(at)
        .bind(pg_array(ids))
        .execute(&mut *tx)
        .await?;
        return Ok(());
    }
    for chunk in ids.chunks(LIST) {
        let sql = format!(
            "UPDATE trials SET status = ?, started_at = COALESCE(started_at, ?) WHERE status = 'queued' AND id IN ({})",
            placeholders(backend, 3, chunk.len(), 1).replace(['(', ')'], "")
        );
        let q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(next.as_str()).bind(at);
        chunk.iter().fold(q, |q, id| q.bind(*id)).execute(&mut *tx).await?;
    }
    Ok(())
}

/// Sets trials' high-water marks, `(trial_id, mark)`: an upsert into the
/// narrow `trial_marks` (migrations/sqlite/0008), a statement per
/// [`LIST`] trials on SQLite, one of two arrays on PostgreSQL.
pub(crate) async fn set_marks(tx: &mut crate::store::db::Conn, marks: &[(i64, i64)]) -> Result<(), sqlx::Error> {
    let backend = Backend::of_conn(tx);
    if backend == Backend::Postgres {
        if !marks.is_empty() {
            sqlx::query(
                "INSERT INTO trial_marks (trial_id, high_water) SELECT * FROM unnest($1::text::int8[], $2::text::int8[]) \
                 ON CONFLICT (trial_id) DO UPDATE SET high_water = excluded.high_water",
            )
            .bind(pg_array(marks.iter().map(|m| m.0)))
            .bind(pg_array(marks.iter().map(|m| m.1)))
            .execute(&mut *tx)
            .await?;
        }
        return Ok(());
    }
    for chunk in marks.chunks(LIST) {
        let sql = format!(
            "INSERT INTO trial_marks (trial_id, high_water) VALUES {} ON CONFLICT (trial_id) DO UPDATE SET high_water = excluded.high_water",
            placeholders(backend, 1, chunk.len(), 2)
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for (a, b) in chunk {
            q = q.bind(*a).bind(*b);
        }
        q.execute(&mut *tx).await?;
    }
    Ok(())
}

/// Advances a trial's high-water mark from `mark` over the contiguous
/// seqs stored after it: O(new samples), not a scan of the trial.
async fn advance_mark(tx: &mut crate::store::db::Conn, trial_id: i64, mut mark: i64) -> Result<i64, sqlx::Error> {
    loop {
        let next = rows::seqs_after(tx, trial_id, mark, 1000).await?;
        for s in &next {
            if *s != mark + 1 {
                break;
            }
            mark = *s;
        }
        // Go on only when this whole page was contiguous and there may be more.
        if next.len() < 1000 || next.last().is_some_and(|&l| l != mark) {
            return Ok(mark);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Statuses, STATUS_WRITE_PERIOD};
    use std::time::{Duration, Instant};

    #[test]
    fn a_robots_status_is_written_at_most_once_a_period_and_the_latest_is_never_lost() {
        let t0 = Instant::now();
        let mut s = Statuses::default();
        s.offer(1, "a".into(), 0.0);
        let due = s.take_due(t0);
        assert_eq!(due, vec![(1, ("a".to_string(), 0.0))], "a robot's first status is written at once");
        s.settle(due, true, t0);
        // Three more within the period: none is written, the latest waits.
        for (i, text) in ["b", "c", "d"].iter().enumerate() {
            let at = t0 + Duration::from_millis(250 * (i as u64 + 1));
            s.offer(1, text.to_string(), i as f64);
            assert!(s.take_due(at).is_empty(), "status {text} written within the period");
        }
        assert_eq!(s.next_due(t0 + Duration::from_millis(750)), Some(Duration::from_millis(250)));
        // Once due, the latest is written; a failed write keeps it pending,
        // unless a newer one came meanwhile.
        let due = s.take_due(t0 + STATUS_WRITE_PERIOD);
        assert_eq!(due, vec![(1, ("d".to_string(), 2.0))]);
        s.settle(due.clone(), false, t0 + STATUS_WRITE_PERIOD);
        assert_eq!(s.take_due(t0 + STATUS_WRITE_PERIOD), due, "a failed write is retried");
        s.offer(1, "e".into(), 3.0);
        s.settle(due, false, t0 + STATUS_WRITE_PERIOD);
        assert_eq!(s.take_due(t0 + STATUS_WRITE_PERIOD), vec![(1, ("e".to_string(), 3.0))], "a newer status wins over a failed one");
        // Another robot is not held back by the first.
        s.offer(2, "x".into(), 0.0);
        assert_eq!(s.take_due(t0 + STATUS_WRITE_PERIOD).len(), 1);
        assert_eq!(s.next_due(t0), None, "nothing pending");
    }
}
