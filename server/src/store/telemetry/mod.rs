//! A trial's stored telemetry: rows while it runs, compact blocks once sealed.
//!
//! Samples arrive as rows (trial, seq, t, the sample in [`row`]'s binary
//! layout, 112–160 bytes), stored exactly once per (trial, seq) with O(batch) acks; where each
//! backend keeps them and how they are read by trial is [`rows`]'s (on
//! SQLite a log in arrival order with its per-trial index built about once
//! a second). Once a trial is sealed (it holds exactly 0..total and takes
//! no more samples), the [`Compactor`] rewrites its rows into blocks of
//! `telemetry_blocks` ([`block`]: columnar, XOR-predicted and deflated,
//! lossless, about 60–80 bytes a sample), one block of up to 1000 samples per
//! transaction, so an agent's commit never waits more than a few ms on it.
//! It also converts every sealed trial of an existing database at start
//! (migration `0005_telemetry_blocks.sql` adds the table).
//!
//! Readers go through [`load`] and [`count`], which see the rows and the
//! blocks in one read transaction, so a compaction running meanwhile never
//! hides or doubles a sample.

pub mod block;
pub mod row;
pub mod rows;

use crate::store::db::Pool;
use aros_agent::record::TickRecord;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::Notify;

/// Why stored telemetry could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Db(#[from] sqlx::Error),
    #[error("trial {trial_id}: the telemetry block at seq {first_seq} is damaged: {source}")]
    Block { trial_id: i64, first_seq: i64, source: block::BlockError },
}

/// Samples stored for the trial, in rows and blocks (one read transaction).
pub async fn count(pool: &Pool, trial_id: i64) -> Result<i64, sqlx::Error> {
    let mut tx = pool.begin().await?;
    repeatable(pool, &mut tx).await?;
    let (in_blocks,): (i64,) =
        sqlx::query_as("SELECT CAST(COALESCE(SUM(samples), 0) AS BIGINT) FROM telemetry_blocks WHERE trial_id = $1").bind(trial_id).fetch_one(&mut *tx).await?;
    let in_rows = rows::count(&mut tx, trial_id, 0, i64::MAX).await?;
    tx.commit().await?;
    Ok(in_blocks + in_rows)
}

/// One snapshot for every read of a transaction. SQLite's read transaction
/// is one; on PostgreSQL, READ COMMITTED (the default) takes a snapshot per
/// statement, so a block the compactor committed between two reads would
/// be in neither.
async fn repeatable(pool: &Pool, tx: &mut crate::store::db::Tx) -> Result<(), sqlx::Error> {
    if crate::store::db::Backend::of_pool(pool) == crate::store::db::Backend::Postgres {
        sqlx::query("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ").execute(&mut **tx).await?;
    }
    Ok(())
}

/// Every stored sample of the trial with its seq, in seq order, decoded on
/// the blocking pool. A row that is not a record (it cannot be one: the
/// link checks them) is skipped, as before blocks existed.
pub async fn load(pool: &Pool, trial_id: i64) -> Result<Vec<(i64, TickRecord)>, LoadError> {
    let mut tx = pool.begin().await?;
    repeatable(pool, &mut tx).await?;
    let blocks: Vec<(i64, Vec<u8>)> =
        sqlx::query_as("SELECT first_seq, bytes FROM telemetry_blocks WHERE trial_id = $1 ORDER BY first_seq").bind(trial_id).fetch_all(&mut *tx).await?;
    let rows = rows::read(&mut tx, trial_id, 0, i64::MAX, i64::MAX).await?;
    tx.commit().await?;
    let decoded = tokio::task::spawn_blocking(move || -> Result<Vec<(i64, TickRecord)>, LoadError> {
        let mut out = Vec::with_capacity(rows.len() + blocks.len() * block::BLOCK_SAMPLES);
        for (first_seq, bytes) in &blocks {
            let records = block::decode(bytes).map_err(|source| LoadError::Block { trial_id, first_seq: *first_seq, source })?;
            out.extend(records.into_iter().enumerate().map(|(i, r)| (first_seq + i as i64, r)));
        }
        out.extend(rows.iter().filter_map(|(seq, s)| row::decode(s).ok().map(|r| (*seq, r))));
        out.sort_by_key(|(seq, _)| *seq);
        out.dedup_by_key(|(seq, _)| *seq);
        Ok(out)
    })
    .await;
    decoded.unwrap_or_else(|e| Err(LoadError::Db(sqlx::Error::Protocol(format!("telemetry decoding panicked: {e}")))))
}

/// One stored sample with its raw inputs' JSON, if it has any.
#[derive(Debug, Clone)]
pub struct Stored {
    pub seq: i64,
    pub record: TickRecord,
    pub inputs: Option<Vec<u8>>,
}

impl Stored {
    /// The raw inputs, parsed (none when the sample has none).
    pub fn raw_inputs(&self) -> Result<Vec<aros_agent::raw_input::RawInput>, serde_json::Error> {
        self.inputs.as_deref().map_or(Ok(Vec::new()), serde_json::from_slice)
    }
}

/// The trial's stored samples with seq in `from..from + limit`, with
/// their raw inputs, in seq order (one read transaction): a page of a
/// trial read without holding the rest of it ([`load`] holds it all).
pub async fn load_page(pool: &Pool, trial_id: i64, from: i64, limit: i64) -> Result<Vec<Stored>, LoadError> {
    let to = from.saturating_add(limit.max(1)) - 1;
    let mut tx = pool.begin().await?;
    repeatable(pool, &mut tx).await?;
    let blocks: Vec<(i64, Vec<u8>)> =
        sqlx::query_as("SELECT first_seq, bytes FROM telemetry_blocks WHERE trial_id = $1 AND first_seq <= $3 AND first_seq + samples > $2 ORDER BY first_seq")
            .bind(trial_id)
            .bind(from)
            .bind(to)
            .fetch_all(&mut *tx)
            .await?;
    let rows = rows::read(&mut tx, trial_id, from, to, i64::MAX).await?;
    tx.commit().await?;
    let decoded = tokio::task::spawn_blocking(move || -> Result<Vec<Stored>, LoadError> {
        let mut out = Vec::with_capacity(rows.len() + blocks.len() * block::BLOCK_SAMPLES);
        for (first_seq, bytes) in &blocks {
            let (records, inputs) = block::decode_with(bytes).map_err(|source| LoadError::Block { trial_id, first_seq: *first_seq, source })?;
            for (i, (record, inputs)) in records.into_iter().zip(inputs).enumerate() {
                let seq = first_seq + i as i64;
                if (from..=to).contains(&seq) {
                    out.push(Stored { seq, record, inputs });
                }
            }
        }
        out.extend(
            rows.iter().filter_map(|(seq, s)| row::split(s).ok().map(|(record, inputs)| Stored { seq: *seq, record, inputs: inputs.map(<[u8]>::to_vec) })),
        );
        out.sort_by_key(|s| s.seq);
        out.dedup_by_key(|s| s.seq);
        Ok(out)
    })
    .await;
    decoded.unwrap_or_else(|e| Err(LoadError::Db(sqlx::Error::Protocol(format!("telemetry decoding panicked: {e}")))))
}

/// Every stored sample of the trial, a page at a time, in seq order: `each`
/// is called with each page of up to [`block::BLOCK_SAMPLES`] samples.
/// Memory holds one page.
pub async fn for_each_page<E: From<LoadError>>(pool: &Pool, trial_id: i64, mut each: impl FnMut(Vec<Stored>) -> Result<(), E>) -> Result<(), E> {
    let mut from = 0i64;
    loop {
        let page = load_page(pool, trial_id, from, block::BLOCK_SAMPLES as i64).await?;
        let Some(last) = page.last().map(|s| s.seq) else {
            // A whole page missing (rows may start past a gap): look past it once.
            let (block,): (Option<i64>,) = sqlx::query_as("SELECT MIN(first_seq) FROM telemetry_blocks WHERE trial_id = $1 AND first_seq >= $2")
                .bind(trial_id)
                .bind(from)
                .fetch_one(pool)
                .await
                .map_err(LoadError::from)?;
            let mut conn = pool.acquire().await.map_err(LoadError::from)?;
            let row = rows::read(&mut conn, trial_id, from, i64::MAX, 1).await.map_err(LoadError::from)?.first().map(|(seq, _)| *seq);
            let next = [block, row].into_iter().flatten().min();
            match next {
                Some(n) if n > from => {
                    from = n;
                    continue;
                }
                _ => return Ok(()),
            }
        };
        each(page)?;
        from = last + 1;
    }
}

/// Only the records, in seq order.
pub async fn records(pool: &Pool, trial_id: i64) -> Result<Vec<TickRecord>, LoadError> {
    Ok(load(pool, trial_id).await?.into_iter().map(|(_, r)| r).collect())
}

/// Rewrites a sealed trial's rows into blocks, a block per transaction,
/// then marks it compacted. Rows that do not decode stay rows. Returns the
/// samples moved.
pub async fn compact(pool: &Pool, trial_id: i64) -> Result<usize, sqlx::Error> {
    let mut after = -1i64;
    let mut moved = 0;
    loop {
        let rows = rows::read(&mut *pool.acquire().await?, trial_id, after + 1, i64::MAX, block::BLOCK_SAMPLES as i64).await?;
        let Some(&(first, _)) = rows.first() else { break };
        // A run of consecutive seqs that all decode.
        let (run, next_after) = tokio::task::spawn_blocking(move || {
            let mut run = Vec::new();
            for (i, (seq, s)) in rows.iter().enumerate() {
                match row::split(s) {
                    Ok((r, inputs)) if *seq == first + i as i64 => run.push((r, inputs.map(<[u8]>::to_vec))),
                    // A gap ends the run; a row that is no record stays a row.
                    Ok(_) => break,
                    Err(_) if run.is_empty() => return (run, *seq),
                    Err(_) => break,
                }
            }
            let last = first + run.len() as i64 - 1;
            (run, last)
        })
        .await
        .unwrap_or((Vec::new(), first));
        after = next_after;
        if run.is_empty() {
            continue;
        }
        let n = run.len() as i64;
        let bytes = tokio::task::spawn_blocking(move || {
            let (records, inputs): (Vec<TickRecord>, Vec<Option<Vec<u8>>>) = run.into_iter().unzip();
            block::encode_with(&records, &inputs.iter().map(|i| i.as_deref()).collect::<Vec<_>>())
        })
        .await
        .map_err(|e| sqlx::Error::Protocol(e.to_string()))?;
        let mut tx = pool.begin().await?;
        sqlx::query("INSERT INTO telemetry_blocks (trial_id, first_seq, samples, bytes) VALUES ($1, $2, $3, $4)")
            .bind(trial_id)
            .bind(first)
            .bind(n)
            .bind(bytes)
            .execute(&mut *tx)
            .await?;
        rows::delete(&mut tx, trial_id, first, first + n - 1).await?;
        tx.commit().await?;
        moved += n as usize;
    }
    sqlx::query("UPDATE trials SET compacted = 1 WHERE id = $1 AND sealed = 1").bind(trial_id).execute(pool).await?;
    Ok(moved)
}

/// The background task that compacts sealed trials: woken after a seal,
/// and every [`Compactor::PERIOD`] for seals it was not told of.
#[derive(Clone)]
pub struct Compactor {
    wake: Arc<Notify>,
}

impl Compactor {
    /// How often it looks for sealed trials without being woken.
    pub const PERIOD: Duration = Duration::from_secs(2);

    /// Starts the task on `pool` (inside a Tokio runtime).
    pub fn start(pool: Pool) -> Self {
        let wake = Arc::new(Notify::new());
        let w = wake.clone();
        tokio::spawn(async move {
            // Whether rounds since the last give-back compacted anything.
            let mut compacted = false;
            loop {
                match Self::round(&pool).await {
                    Ok(Some(true)) => {
                        compacted = true;
                        continue;
                    }
                    Ok(more) => {
                        // Caught up: the rows it replaced give their disk
                        // back (SQLite; PostgreSQL's autovacuum does it).
                        let sqlite = crate::store::db::Backend::of_pool(&pool) == crate::store::db::Backend::Sqlite;
                        if (std::mem::take(&mut compacted) || more.is_some()) && sqlite {
                            if let Err(e) = crate::store::db::give_back_space(&pool).await {
                                tracing::warn!(error = %e, "cannot give back the compacted telemetry's disk");
                            }
                        }
                    }
                    Err(e) => tracing::warn!(error = %e, "telemetry compaction failed"),
                }
                let _ = tokio::time::timeout(Self::PERIOD, w.notified()).await;
                if pool.is_closed() {
                    break;
                }
            }
        });
        Self { wake }
    }

    /// A trial was sealed: compact it soon.
    pub fn wake(&self) {
        self.wake.notify_one();
    }

    /// Compacts some sealed trials: `Some(true)` when more may wait,
    /// `Some(false)` when it compacted the last, `None` when there were none.
    async fn round(pool: &Pool) -> Result<Option<bool>, sqlx::Error> {
        let ids: Vec<(i64,)> = sqlx::query_as("SELECT id FROM trials WHERE sealed = 1 AND compacted = 0 ORDER BY id LIMIT 8").fetch_all(pool).await?;
        for &(id,) in &ids {
            compact(pool, id).await?;
        }
        Ok(match ids.len() {
            0 => None,
            8 => Some(true),
            _ => Some(false),
        })
    }
}
