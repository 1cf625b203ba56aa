//! Where each backend keeps a running trial's rows, and how they are
//! written and read by trial: the one place that knows.
//!
//! **PostgreSQL** keeps them in `telemetry`, keyed on (trial_id, seq): its
//! B-tree inserts are logged as small records, and the key makes storage
//! exactly-once by itself (`ON CONFLICT DO NOTHING`). No foreign key ties
//! a row to its trial (its per-row trigger was a third of an insert's
//! cost, migration `0005_telemetry_without_fk.sql`): the writer checks the
//! trial, and a trial is deleted with its last rows under the write lock.
//!
//! **SQLite** logs whole pages. With an index on (trial_id, seq), each
//! sample lands in the leaf of its own trial, so a round carrying one
//! sample of each of a thousand trials writes a thousand 4 KiB index pages
//! to the WAL: at 25 Hz that is one page per sample, 100 MB/s, and the
//! link's writer was busy 100 % of the time at 1000 agents (the ingest
//! benchmark, docs/ingest.md). So on SQLite `telemetry` is a log in arrival order
//! with no per-trial index (migration `0007_telemetry_log.sql`), and the
//! per-trial index is kept by hand and built late:
//!
//! - `telemetry_index (trial_id, seq) → row` holds every row up to the
//!   watermark `telemetry_indexed.upto`, and every row that came ahead of a
//!   gap (indexed as it is stored, so the ingest's gap lookups find it).
//! - [`TailIndexing`], run by the writer about once a second
//!   ([`INDEX_PERIOD`]), reads the keys of the rows past the watermark
//!   once, outside the write lock, and indexes them sorted by trial, a
//!   part at a time between rounds: each trial's leaf is written once per
//!   second, not once per sample.
//! - Readers take the indexed rows and the tail (rows past the watermark,
//!   a second of the fleet's samples at most), the tail without what is
//!   indexed already, in one read transaction.
//!
//! Exactly-once rests on the high-water mark, which the writer reads and
//! advances in its transaction (one writer at a time on either backend): a
//! row at or below a trial's mark is stored already and is dropped; the
//! chain that continues the mark is new up to the first row stored earlier
//! ahead of a gap (one lookup per trial and round finds it: every stored
//! row past the mark is in SQLite's index); the rows from there on are
//! looked up one by one ([`insert_checked`]). SQLite's log ids come from
//! `AUTOINCREMENT`, so a row appended after a delete can never fall at or
//! below the watermark unindexed.

use crate::store::db::{placeholders, Backend, Conn};
use std::time::Duration;

/// How often the writer indexes SQLite's tail ([`TailIndexing`]).
pub const INDEX_PERIOD: Duration = Duration::from_secs(1);
/// Entries per `VALUES` list (three parameters each at most).
const LIST: usize = 300;
/// Rows per multi-row INSERT on SQLite (4 parameters each, well under its limit).
const INSERT_ROWS: usize = 500;

/// One row to store: trial, seq, trial time [s], the record's row ([`super::row`]).
pub type NewRow<'a> = (i64, i64, f64, &'a [u8]);

/// Rows on SQLite's tail not yet in the index (`$1`: the trial).
macro_rules! sqlite_tail {
    () => {
        "FROM telemetry WHERE id > (SELECT upto FROM telemetry_indexed) AND trial_id = $1 \
         AND NOT EXISTS (SELECT 1 FROM telemetry_index i WHERE i.trial_id = telemetry.trial_id AND i.seq = telemetry.seq)"
    };
}
const SQLITE_TAIL: &str = sqlite_tail!();
/// Those of them with seq in `$2..=$3`, deleted.
const SQLITE_TAIL_DELETE: &str = concat!("DELETE ", sqlite_tail!(), " AND seq BETWEEN $2 AND $3");

/// Samples per trial in one insert from which SQLite indexes them at once:
/// a flood's rounds carry hundreds per trial, so each trial's leaf is
/// written once for many entries anyway, and deferring would only read
/// them again; a 25 Hz fleet's rounds carry about one.
pub const INDEX_AT_ONCE: usize = 8;

/// Stores rows known not to be stored (the chains that continue each
/// trial's mark) of `trials` trials: on SQLite, appended to the log and
/// left to [`TailIndexing`], or indexed at once when they are at least
/// [`INDEX_AT_ONCE`] per trial; on PostgreSQL, inserted without the key's
/// conflict check (`insert_postgres_new`).
pub async fn insert_new(conn: &mut Conn, rows: &[NewRow<'_>], trials: usize) -> Result<Appended, sqlx::Error> {
    if Backend::of_conn(conn) == Backend::Postgres && !rows.is_empty() {
        return insert_postgres_new(conn, rows).await.map(|()| Appended::Nothing);
    }
    insert(conn, rows, rows.len() >= INDEX_AT_ONCE * trials.max(1)).await
}

/// PostgreSQL's insert of rows known not to be stored: a plain `INSERT`,
/// without the conflict check, in a savepoint; should one be stored after
/// all (another replica's writer stored it while its agent was there), the
/// savepoint is rolled back and they go in under the key. The check (`ON
/// CONFLICT DO NOTHING`) cost a quarter to a third of the insert: 7.5–9.6
/// µs a row in six rows with it, 5.6–7.3 in three without, at 1000 agents
/// in the ingest benchmark (docs/ingest.md). Every write transaction holds the write lock
/// ([`crate::store::db::begin_write`]), so nothing else inserts meanwhile.
async fn insert_postgres_new(conn: &mut Conn, rows: &[NewRow<'_>]) -> Result<(), sqlx::Error> {
    sqlx::query("SAVEPOINT fresh_rows").execute(&mut *conn).await?;
    let mut plain = Ok(());
    for chunk in rows.chunks(POSTGRES_INSERT_ROWS) {
        plain = insert_postgres(conn, chunk, false).await;
        if plain.is_err() {
            break;
        }
    }
    match plain {
        Ok(()) => Ok(()),
        Err(e) if e.as_database_error().is_some_and(|d| d.is_unique_violation()) => {
            sqlx::query("ROLLBACK TO SAVEPOINT fresh_rows").execute(&mut *conn).await?;
            for chunk in rows.chunks(POSTGRES_INSERT_ROWS) {
                insert_postgres(conn, chunk, true).await?;
            }
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// Stores rows that may be stored already (ahead of a gap, or written
/// outside the link): each (trial, seq) once. On SQLite the stored ones
/// are looked up in the index first, and the new ones are indexed at once.
pub async fn insert_checked(conn: &mut Conn, rows: &[NewRow<'_>]) -> Result<Appended, sqlx::Error> {
    match Backend::of_conn(conn) {
        Backend::Postgres => insert(conn, rows, false).await,
        Backend::Sqlite => {
            let mut rows: Vec<NewRow<'_>> = rows.to_vec();
            rows.sort_by_key(|r| (r.0, r.1));
            rows.dedup_by_key(|r| (r.0, r.1));
            let keys: Vec<(i64, i64)> = rows.iter().map(|r| (r.0, r.1)).collect();
            let stored = stored_of(conn, &keys).await?;
            rows.retain(|r| !stored.contains(&(r.0, r.1)));
            insert(conn, &rows, true).await
        }
    }
}

/// Which of `keys` (trial, seq) are stored, on SQLite: each in the index
/// or in the tail.
async fn stored_of(conn: &mut Conn, keys: &[(i64, i64)]) -> Result<std::collections::HashSet<(i64, i64)>, sqlx::Error> {
    let mut out = std::collections::HashSet::new();
    for chunk in keys.chunks(LIST) {
        let list = placeholders(Backend::Sqlite, 1, chunk.len(), 2);
        let sql = format!(
            "SELECT trial_id, seq FROM telemetry_index WHERE (trial_id, seq) IN (VALUES {list}) \
             UNION SELECT trial_id, seq FROM telemetry WHERE id > (SELECT upto FROM telemetry_indexed) AND (trial_id, seq) IN (VALUES {list})"
        );
        let mut q = sqlx::query_as::<_, (i64, i64)>(sqlx::AssertSqlSafe(sql));
        for _ in 0..2 {
            for (t, s) in chunk {
                q = q.bind(*t).bind(*s);
            }
        }
        out.extend(q.fetch_all(&mut *conn).await?);
    }
    Ok(out)
}

/// What one transaction appended to SQLite's log, for [`Appended::settle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Appended {
    /// No rows, or PostgreSQL's.
    Nothing,
    /// Rows `first..=last` (ids), every one indexed.
    Indexed { first: i64, last: i64 },
    /// Some rows left to the tail's indexing.
    Deferred,
}

impl Appended {
    /// Both appends, in this order.
    pub fn then(self, next: Appended) -> Appended {
        match (self, next) {
            (Appended::Deferred, _) | (_, Appended::Deferred) => Appended::Deferred,
            (Appended::Nothing, a) | (a, Appended::Nothing) => a,
            (Appended::Indexed { first, .. }, Appended::Indexed { last, .. }) => Appended::Indexed { first, last },
        }
    }

    /// Moves SQLite's watermark over rows appended already indexed when
    /// nothing before them waits for the tail's indexing, so that a
    /// flood's rows never join the tail (ids grow and are never reused:
    /// `AUTOINCREMENT`).
    pub async fn settle(self, conn: &mut Conn) -> Result<(), sqlx::Error> {
        if let Appended::Indexed { first, last } = self {
            sqlx::query("UPDATE telemetry_indexed SET upto = $1 WHERE upto >= $2").bind(last).bind(first - 1).execute(&mut *conn).await?;
        }
        Ok(())
    }
}

async fn insert(conn: &mut Conn, rows: &[NewRow<'_>], index_now: bool) -> Result<Appended, sqlx::Error> {
    if rows.is_empty() {
        return Ok(Appended::Nothing);
    }
    if Backend::of_conn(conn) == Backend::Postgres {
        for chunk in rows.chunks(POSTGRES_INSERT_ROWS) {
            insert_postgres(conn, chunk, true).await?;
        }
        return Ok(Appended::Nothing);
    }
    // SQLite: the rows get the ids after the largest one (single writer,
    // in the caller's transaction), so they are indexed in one statement.
    let before = if index_now { Some(sqlx::query_scalar::<_, i64>("SELECT COALESCE(MAX(id), 0) FROM telemetry").fetch_one(&mut *conn).await?) } else { None };
    for chunk in rows.chunks(INSERT_ROWS) {
        let sql = format!("INSERT INTO telemetry (trial_id, seq, t, sample) VALUES {}", placeholders(Backend::Sqlite, 1, chunk.len(), 4));
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for (trial_id, seq, t, row) in chunk {
            q = q.bind(*trial_id).bind(*seq).bind(*t).bind(*row);
        }
        q.execute(&mut *conn).await?;
    }
    let Some(before) = before else { return Ok(Appended::Deferred) };
    sqlx::query("INSERT INTO telemetry_index (trial_id, seq, row) SELECT trial_id, seq, id FROM telemetry WHERE id > $1 ORDER BY trial_id, seq")
        .bind(before)
        .execute(&mut *conn)
        .await?;
    let last: i64 = sqlx::query_scalar("SELECT MAX(id) FROM telemetry").fetch_one(&mut *conn).await?;
    Ok(Appended::Indexed { first: before + 1, last })
}

/// Rows per PostgreSQL insert at most (a round's 20 000 samples are one).
const POSTGRES_INSERT_ROWS: usize = 20_000;

/// PostgreSQL's insert of any number of rows in one statement of six
/// parameters, the same text every time ([`crate::store::db::pg_array`]): the
/// keys and times as array literals, the records' bytes end to end in one
/// `bytea` with each one's offset and length. Against 500-row `VALUES`
/// lists (2000 parameters, and a new statement to parse and plan for each
/// round's last, shorter list), measured with the ingest benchmark
/// (docs/ingest.md).
async fn insert_postgres(conn: &mut Conn, rows: &[NewRow<'_>], checked: bool) -> Result<(), sqlx::Error> {
    use crate::store::db::pg_array;
    let mut bytes = Vec::with_capacity(rows.iter().map(|r| r.3.len()).sum());
    let mut offsets = Vec::with_capacity(rows.len());
    for r in rows {
        offsets.push(bytes.len() + 1);
        bytes.extend_from_slice(r.3);
    }
    macro_rules! insert {
        ($($tail:literal)?) => {
            concat!(
                "INSERT INTO telemetry (trial_id, seq, t, sample) ",
                "SELECT u.trial_id, u.seq, u.t, substring($4::bytea FROM u.off FOR u.len) ",
                "FROM unnest($1::text::int8[], $2::text::int8[], $3::text::float8[], $5::text::int4[], $6::text::int4[]) AS u(trial_id, seq, t, off, len)"
                $(, $tail)?
            )
        };
    }
    sqlx::query(if checked { insert!(" ON CONFLICT DO NOTHING") } else { insert!() })
        .bind(pg_array(rows.iter().map(|r| r.0)))
        .bind(pg_array(rows.iter().map(|r| r.1)))
        .bind(pg_array(rows.iter().map(|r| r.2)))
        .bind(bytes)
        .bind(pg_array(offsets))
        .bind(pg_array(rows.iter().map(|r| r.3.len())))
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// SQLite's indexing of the rows past the watermark, a part at a time.
/// [`TailIndexing::start`] reads the tail's keys `(trial, seq, row)` once,
/// as one row (a JSON array), on a connection of its own and outside the
/// write lock, and sorts them by trial; each [`TailIndexing::step`]
/// indexes the next [`TailIndexing::PART`] of them (or a
/// [`TailIndexing::MAX_PARTS`]th) in the writer's
/// transaction, so each trial's leaf is still written about once per
/// indexing and the writer runs one small part between two rounds. The
/// last part moves the watermark. A row deleted meanwhile (its trial
/// deleted or compacted) is not indexed. A part does not scan the whole
/// tail for its trials (`trial_id % 8`): that is eight scans of a second's
/// rows each second, up to 68 ms a part at 1000 agents in the ingest
/// benchmark (docs/ingest.md). Meanwhile readers find an indexed row once: the
/// tail leaves out what is indexed.
#[derive(Debug, Clone)]
pub struct TailIndexing {
    /// The tail's keys as read, sorted by (trial, seq).
    keys: Vec<(i64, i64, i64)>,
    /// Keys indexed so far.
    done: usize,
    /// The tail's last row as read: the watermark once all are indexed.
    last: i64,
}

impl TailIndexing {
    /// Keys indexed per part, unless that would take more than
    /// [`TailIndexing::MAX_PARTS`] parts.
    pub const PART: usize = 2000;
    /// Parts of one indexing at most: the writer runs one part between two
    /// rounds, so a tail of any size (a flood beside a 25 Hz fleet) is
    /// indexed within this many rounds and the tail cannot outgrow it.
    pub const MAX_PARTS: usize = 16;

    /// Keys in each part of this indexing.
    fn part_len(&self) -> usize {
        Self::PART.max(self.keys.len().div_ceil(Self::MAX_PARTS))
    }

    /// The indexing of the rows stored so far past the watermark, read in
    /// one statement (one snapshot); None on PostgreSQL, or when there are
    /// none.
    pub async fn start(conn: &mut Conn) -> Result<Option<Self>, sqlx::Error> {
        if Backend::of_conn(conn) == Backend::Postgres {
            return Ok(None);
        }
        let (last, keys): (Option<i64>, String) = sqlx::query_as(
            "SELECT MAX(id), CAST(json_group_array(json_array(trial_id, seq, id)) AS TEXT) FROM telemetry \
             WHERE id > (SELECT upto FROM telemetry_indexed)",
        )
        .fetch_one(&mut *conn)
        .await?;
        let Some(last) = last else { return Ok(None) };
        // A second of a fleet's keys (25 000 at 1000 agents) is parsed and
        // sorted on a blocking thread, not the caller's (the writer's).
        let keys = tokio::task::spawn_blocking(move || {
            let mut keys: Vec<(i64, i64, i64)> = serde_json::from_str(&keys)?;
            keys.sort_unstable();
            Ok::<_, serde_json::Error>(keys)
        })
        .await
        .map_err(|e| sqlx::Error::Decode(Box::new(e)))?
        .map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
        Ok(Some(Self { keys, done: 0, last }))
    }

    /// Indexes the next part (in the caller's write transaction); true when
    /// that was the last one and the watermark has moved. Returns the rows
    /// indexed too.
    pub async fn step(&mut self, conn: &mut Conn) -> Result<(bool, u64), sqlx::Error> {
        let end = (self.done + self.part_len()).min(self.keys.len());
        let part = serde_json::to_string(&self.keys[self.done..end]).map_err(|e| sqlx::Error::Encode(Box::new(e)))?;
        let r = sqlx::query(
            "INSERT INTO telemetry_index (trial_id, seq, row) SELECT value->>0, value->>1, value->>2 FROM json_each($1) \
             WHERE EXISTS (SELECT 1 FROM telemetry WHERE id = value->>2) ON CONFLICT DO NOTHING",
        )
        .bind(part)
        .execute(&mut *conn)
        .await?;
        self.done = end;
        let done = self.done == self.keys.len();
        if done {
            sqlx::query("UPDATE telemetry_indexed SET upto = MAX(upto, $1)").bind(self.last).execute(&mut *conn).await?;
        }
        Ok((done, r.rows_affected()))
    }

    /// Every part at once (a test's, or a caller's that wants the tail empty).
    pub async fn run(conn: &mut Conn) -> Result<u64, sqlx::Error> {
        let mut n = 0;
        if let Some(mut ix) = Self::start(conn).await? {
            loop {
                let (done, k) = ix.step(conn).await?;
                n += k;
                if done {
                    break;
                }
            }
        }
        Ok(n)
    }
}

/// The SQL expression for the first seq stored past a trial's mark (a row
/// that came ahead of a gap), `trial` and `mark` being SQL expressions:
/// every stored row past the mark is in SQLite's index (the tail holds
/// none: see the module's doc).
pub fn first_after_sql(backend: Backend, trial: &str, mark: &str) -> String {
    let table = match backend {
        Backend::Sqlite => "telemetry_index",
        Backend::Postgres => "telemetry",
    };
    format!("(SELECT MIN(seq) FROM {table} WHERE trial_id = {trial} AND seq > {mark})")
}

/// Up to `limit` stored seqs of the trial after `after`, in order, of the
/// rows past the trial's mark (on SQLite, all in the index).
pub async fn seqs_after(conn: &mut Conn, trial_id: i64, after: i64, limit: i64) -> Result<Vec<i64>, sqlx::Error> {
    let sql = match Backend::of_conn(conn) {
        Backend::Sqlite => "SELECT seq FROM telemetry_index WHERE trial_id = $1 AND seq > $2 ORDER BY seq LIMIT $3",
        Backend::Postgres => "SELECT seq FROM telemetry WHERE trial_id = $1 AND seq > $2 ORDER BY seq LIMIT $3",
    };
    let rows: Vec<(i64,)> = sqlx::query_as(sql).bind(trial_id).bind(after).bind(limit).fetch_all(&mut *conn).await?;
    Ok(rows.into_iter().map(|(s,)| s).collect())
}

/// The trial's rows with seq in `from..=to`, in seq order, at most `limit`:
/// seq and the row's bytes ([`super::row`]; older rows are JSON text, read
/// as its bytes).
pub async fn read(conn: &mut Conn, trial_id: i64, from: i64, to: i64, limit: i64) -> Result<Vec<(i64, Vec<u8>)>, sqlx::Error> {
    let sql = match Backend::of_conn(conn) {
        Backend::Sqlite => format!(
            "SELECT seq, CAST(sample AS BLOB) FROM (SELECT i.seq AS seq, t.sample AS sample FROM telemetry_index i JOIN telemetry t ON t.id = i.row \
             WHERE i.trial_id = $1 AND i.seq BETWEEN $2 AND $3 UNION ALL SELECT seq, sample {SQLITE_TAIL} AND seq BETWEEN $2 AND $3) ORDER BY seq LIMIT $4"
        ),
        Backend::Postgres => "SELECT seq, sample FROM telemetry WHERE trial_id = $1 AND seq BETWEEN $2 AND $3 ORDER BY seq LIMIT $4".to_string(),
    };
    sqlx::query_as(sqlx::AssertSqlSafe(sql)).bind(trial_id).bind(from).bind(to).bind(limit).fetch_all(&mut *conn).await
}

/// How many rows the trial has with seq in `from..=to`.
pub async fn count(conn: &mut Conn, trial_id: i64, from: i64, to: i64) -> Result<i64, sqlx::Error> {
    let sql = match Backend::of_conn(conn) {
        Backend::Sqlite => format!(
            "SELECT (SELECT COUNT(*) FROM telemetry_index WHERE trial_id = $1 AND seq BETWEEN $2 AND $3) \
             + (SELECT COUNT(*) {SQLITE_TAIL} AND seq BETWEEN $2 AND $3)"
        ),
        Backend::Postgres => "SELECT COUNT(*) FROM telemetry WHERE trial_id = $1 AND seq BETWEEN $2 AND $3".to_string(),
    };
    let (n,): (i64,) = sqlx::query_as(sqlx::AssertSqlSafe(sql)).bind(trial_id).bind(from).bind(to).fetch_one(&mut *conn).await?;
    Ok(n)
}

/// Deletes the trial's rows with seq in `from..=to`; returns how many.
pub async fn delete(conn: &mut Conn, trial_id: i64, from: i64, to: i64) -> Result<u64, sqlx::Error> {
    let statements: &[(&str, bool)] = match Backend::of_conn(conn) {
        Backend::Postgres => &[("DELETE FROM telemetry WHERE trial_id = $1 AND seq BETWEEN $2 AND $3", true)],
        // The tail's rows, the indexed rows, then their entries (counted once).
        Backend::Sqlite => &[
            (SQLITE_TAIL_DELETE, true),
            ("DELETE FROM telemetry WHERE id IN (SELECT row FROM telemetry_index WHERE trial_id = $1 AND seq BETWEEN $2 AND $3)", false),
            ("DELETE FROM telemetry_index WHERE trial_id = $1 AND seq BETWEEN $2 AND $3", true),
        ],
    };
    let mut n = 0;
    for &(sql, counted) in statements {
        let r = sqlx::query(sql).bind(trial_id).bind(from).bind(to).execute(&mut *conn).await?;
        if counted {
            n += r.rows_affected();
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::TailIndexing;

    #[test]
    fn an_indexing_of_any_size_takes_at_most_max_parts_parts() {
        for n in [0usize, 1, 1999, 2000, 25_000, 32_001, 250_000, 1_000_003] {
            let ix = TailIndexing { keys: vec![(0, 0, 0); n], done: 0, last: 1 };
            let len = ix.part_len();
            assert!(len >= TailIndexing::PART, "{n} keys: parts of {len}");
            assert!(n.div_ceil(len) <= TailIndexing::MAX_PARTS, "{n} keys: {} parts", n.div_ceil(len));
            if n <= TailIndexing::PART * TailIndexing::MAX_PARTS {
                assert_eq!(len, TailIndexing::PART, "{n} keys: a small tail keeps small parts");
            }
        }
    }
}
