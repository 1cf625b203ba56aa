//! The database: SQLite (the embedded default, in WAL mode) or PostgreSQL
//! (`AROS_DB=postgres://…`, for several replicas on one database), through
//! sqlx's `Any` driver, with each backend's migrations applied at start.
//!
//! The queries are written once, in the dialect both backends agree on:
//! `$N` placeholders, `INSERT … ON CONFLICT DO NOTHING`, `RETURNING id`,
//! 0/1 integer flags and BIGINT integers (`migrations/postgres/` keeps
//! SQLite's column meanings). What differs lives here: how a write
//! transaction takes the single-writer lock ([`begin_write`]), and the
//! fragments in [`Backend`].

use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::{AnyPool, Connection, Executor};
use std::str::FromStr;
use std::time::Duration;

/// The pool every part of the service shares.
pub type Pool = AnyPool;
/// One connection or transaction of [`Pool`].
pub type Conn = sqlx::AnyConnection;
/// A transaction on [`Pool`].
pub type Tx = sqlx::Transaction<'static, sqlx::Any>;

/// Which database a pool talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// The backend of `AROS_DB`: a `postgres://` or `postgresql://` URL, or
    /// else an SQLite file (a path, or a `sqlite://` URL).
    pub fn of(db: &str) -> Self {
        if db.starts_with("postgres://") || db.starts_with("postgresql://") {
            Self::Postgres
        } else {
            Self::Sqlite
        }
    }

    /// The backend `pool` was opened on.
    pub fn of_pool(pool: &Pool) -> Self {
        match pool.connect_options().database_url.scheme() {
            "postgres" | "postgresql" => Self::Postgres,
            _ => Self::Sqlite,
        }
    }

    /// The backend `conn` talks to.
    pub fn of_conn(conn: &Conn) -> Self {
        if conn.backend_name() == <sqlx::Postgres as sqlx::Database>::NAME {
            Self::Postgres
        } else {
            Self::Sqlite
        }
    }

    /// A condition true when the JSON array of strings in column `column`
    /// holds the text bound at `$param`.
    pub fn json_array_holds(self, column: &str, param: usize) -> String {
        match self {
            Self::Sqlite => format!("EXISTS (SELECT 1 FROM json_each({column}) WHERE value = ${param})"),
            Self::Postgres => format!("EXISTS (SELECT 1 FROM json_array_elements_text({column}::json) AS e(value) WHERE e.value = ${param})"),
        }
    }
}

/// Why the database could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("invalid database `{db}`: {source}")]
    Invalid { db: String, source: sqlx::Error },
    #[error("cannot open database `{db}`: {source}")]
    Open { db: String, source: sqlx::Error },
    #[error("cannot migrate database `{db}`: {source}")]
    Migrate { db: String, source: sqlx::migrate::MigrateError },
}

/// Opens (creating an SQLite file if needed) the database `db` and migrates it.
pub async fn connect(db: &str) -> Result<Pool, OpenError> {
    sqlx::any::install_default_drivers();
    let backend = Backend::of(db);
    let url = match backend {
        Backend::Postgres => db.to_string(),
        Backend::Sqlite if db.starts_with("sqlite:") => db.to_string(),
        Backend::Sqlite => format!("sqlite://{db}?mode=rwc"),
    };
    let invalid = |source| OpenError::Invalid { db: db.to_string(), source };
    let opts = AnyConnectOptions::from_str(&url).map_err(invalid)?;
    let pool = match backend {
        Backend::Sqlite => {
            AnyPoolOptions::new()
                .max_connections(8)
                // A file's connection has no peer to lose; the ping sqlx
                // sends before each acquire is a round trip to the
                // connection's thread, one per write round of the link's
                // writer (docs/ingest.md).
                .test_before_acquire(false)
                .after_connect(|conn, _| {
                    Box::pin(async move {
                        // WAL with NORMAL sync; foreign keys; a 5 s busy wait.
                        // Telemetry of many concurrent trials touches many
                        // pages per commit: a 64 MiB page cache per
                        // connection and reads through mmap. No commit
                        // checkpoints: `crate::store::wal` does, in the background,
                        // so the link writer's commits never copy the WAL.
                        for pragma in [
                            "PRAGMA journal_mode = WAL",
                            "PRAGMA synchronous = NORMAL",
                            "PRAGMA foreign_keys = ON",
                            "PRAGMA busy_timeout = 5000",
                            "PRAGMA cache_size = -65536",
                            "PRAGMA mmap_size = 268435456",
                            "PRAGMA wal_autocheckpoint = 0",
                            // A WAL that a checkpoint has copied whole is
                            // cut back to this when it starts over, so a
                            // burst's WAL does not keep its disk.
                            "PRAGMA journal_size_limit = 16777216",
                        ] {
                            conn.execute(pragma).await?;
                        }
                        Ok(())
                    })
                })
                .connect_with(opts)
                .await
        }
        Backend::Postgres => AnyPoolOptions::new().max_connections(16).acquire_timeout(Duration::from_secs(10)).connect_with(opts).await,
    }
    .map_err(|source| OpenError::Open { db: db.to_string(), source })?;
    let migrated = match backend {
        Backend::Sqlite => sqlx::migrate!("../migrations/sqlite").run(&pool).await,
        Backend::Postgres => sqlx::migrate!("../migrations/postgres").run(&pool).await,
    };
    migrated.map_err(|source| OpenError::Migrate { db: db.to_string(), source })?;
    Ok(pool)
}

/// How a write transaction begins on each backend ([`begin_write`]). On
/// PostgreSQL it takes the advisory lock that stands for SQLite's single
/// writer, key 1095913299 ("AROS" in ASCII, 0x4152_4f53), in the same
/// simple query as the `BEGIN`: one round trip instead of two (the link's
/// writer begins about 30 rounds a second at 1000 agents).
fn begin_write_sql(backend: Backend) -> &'static str {
    match backend {
        Backend::Sqlite => "BEGIN IMMEDIATE",
        Backend::Postgres => "BEGIN; SELECT pg_advisory_xact_lock(1095913299)",
    }
}

/// Free pages handed back by one `incremental_vacuum` statement at most:
/// 8 MiB of 4 KiB pages, so that the write lock it takes is short.
pub const VACUUM_STEP_PAGES: i64 = 2048;

/// Gives the disk back after rows were deleted (compaction, retention).
/// On SQLite, whose `auto_vacuum = INCREMENTAL` only marks pages free, it
/// runs `incremental_vacuum` in steps of [`VACUUM_STEP_PAGES`] until no
/// free page is left, then truncates the WAL if a checkpoint can copy it
/// whole now (`wal_checkpoint(TRUNCATE)` waits for no one: it is tried
/// only when nothing is left to copy). On PostgreSQL a plain `VACUUM` of
/// the telemetry tables makes their pages reusable and cuts their empty
/// tail.
pub async fn give_back_space(pool: &Pool) -> Result<(), sqlx::Error> {
    match Backend::of_pool(pool) {
        Backend::Sqlite => {
            for _ in 0..100_000 {
                let (free,): (i64,) = sqlx::query_as("PRAGMA freelist_count").fetch_one(pool).await?;
                if free == 0 {
                    break;
                }
                sqlx::query(sqlx::AssertSqlSafe(format!("PRAGMA incremental_vacuum({VACUUM_STEP_PAGES})"))).execute(pool).await?;
            }
            let (_, log, done): (i64, i64, i64) = sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)").fetch_one(pool).await?;
            if log == done {
                sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(pool).await?;
            }
        }
        Backend::Postgres => {
            sqlx::query("VACUUM telemetry, telemetry_blocks, trials").execute(pool).await?;
        }
    }
    Ok(())
}

/// Begins a transaction that checks and then writes (a robot's trial
/// start, the last operator token, a simulation's rows), serialised with
/// every other such transaction: `BEGIN IMMEDIATE` on SQLite (it takes the
/// write lock first, so two of them never deadlock on the upgrade), and on
/// PostgreSQL a transaction-scoped advisory lock, which serialises them
/// across replicas too.
pub async fn begin_write(pool: &Pool) -> Result<Tx, sqlx::Error> {
    pool.begin_with(begin_write_sql(Backend::of_pool(pool))).await
}

/// [`begin_write`] on a connection the caller holds (the link's writer
/// keeps one, so its rounds skip the pool's check of a connection before
/// it hands one out, a round trip each).
pub async fn begin_write_on(conn: &mut Conn) -> Result<sqlx::Transaction<'_, sqlx::Any>, sqlx::Error> {
    let sql = begin_write_sql(Backend::of_conn(conn));
    conn.begin_with(sql).await
}

/// The variable that points the tests and the ingest benchmark at a
/// PostgreSQL server (`scripts/postgres.sh` starts one and sets it):
/// its maintenance URL, e.g. `postgres://aros@127.0.0.1:5432/postgres`.
pub const TEST_POSTGRES: &str = "AROS_TEST_POSTGRES";

/// The database a test or benchmark keeps in `file`: the SQLite file itself,
/// or, when [`TEST_POSTGRES`] is set, a PostgreSQL database named after the
/// file's path, created on that server if it does not exist yet (so a test
/// that restarts its server finds its data again).
pub async fn scratch_database(file: &std::path::Path) -> Result<String, sqlx::Error> {
    let Ok(server) = std::env::var(TEST_POSTGRES) else {
        return Ok(file.to_string_lossy().into_owned());
    };
    use sha2::Digest;
    let name = format!("aros_{}", &hex::encode(sha2::Sha256::digest(file.to_string_lossy().as_bytes()))[..20]);
    sqlx::any::install_default_drivers();
    let admin = AnyPoolOptions::new().max_connections(1).connect(&server).await?;
    let exists: Option<(i32,)> = sqlx::query_as("SELECT 1 FROM pg_database WHERE datname = $1").bind(&name).fetch_optional(&admin).await?;
    if exists.is_none() {
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&admin).await?;
    }
    admin.close().await;
    let mut url = url::Url::parse(&server).map_err(|e| sqlx::Error::Configuration(e.into()))?;
    url.set_path(&name);
    Ok(url.to_string())
}

/// Seconds since the UNIX epoch.
pub fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// `rows` tuples of `cols` placeholders for a multi-row statement whose
/// only parameters they are: `($1, $2), ($3, $4)` for (Postgres, 1, 2, 2),
/// `(?, ?), (?, ?)` on SQLite. sqlx's `QueryBuilder` writes `?` for the
/// `Any` driver, which PostgreSQL does not take; and SQLite looks a `$N`
/// parameter's name up in a list (`sqlite3_bind_parameter_name`), which
/// makes binding a 2000-parameter insert quadratic (18 % of the server's
/// time in a flood), while anonymous `?` are bound by position.
pub fn placeholders(backend: Backend, first: usize, rows: usize, cols: usize) -> String {
    let mut s = String::with_capacity(rows * cols * 6);
    for r in 0..rows {
        if r > 0 {
            s.push_str(", ");
        }
        s.push('(');
        for c in 0..cols {
            if c > 0 {
                s.push_str(", ");
            }
            match backend {
                Backend::Sqlite => s.push('?'),
                Backend::Postgres => {
                    s.push('$');
                    s.push_str(&(first + r * cols + c).to_string());
                }
            }
        }
        s.push(')');
    }
    s
}

/// A PostgreSQL array literal of numbers, `{1,2,3}`, bound as one text
/// parameter and cast in the statement (`$1::text::int8[]`): sqlx's `Any`
/// driver binds no arrays, and one array parameter keeps a statement's
/// text the same whatever the number of rows, so PostgreSQL parses and
/// plans it once per connection, where a `VALUES` list of as many
/// placeholders as rows is a new statement at each new length (docs/ingest.md). Rust writes integers and floats (`NaN`,
/// `inf` included) as `float8in` and `int8in` read them, floats to the
/// last bit.
pub fn pg_array<T: std::fmt::Display>(items: impl IntoIterator<Item = T>) -> String {
    use std::fmt::Write;
    let mut s = String::from("{");
    for (i, x) in items.into_iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        let _ = write!(s, "{x}");
    }
    s.push('}');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn postgres_write_transactions_take_the_one_write_lock() {
        let aros = i64::from(u32::from_be_bytes(*b"AROS"));
        assert!(begin_write_sql(Backend::Postgres).ends_with(&format!("pg_advisory_xact_lock({aros})")));
    }

    #[test]
    fn placeholders_number_rows_and_columns_in_order() {
        let pg = Backend::Postgres;
        assert_eq!(placeholders(pg, 1, 2, 2), "($1, $2), ($3, $4)");
        assert_eq!(placeholders(pg, 3, 1, 3), "($3, $4, $5)");
        assert_eq!(placeholders(pg, 1, 3, 1), "($1), ($2), ($3)");
        assert_eq!(placeholders(pg, 1, 0, 4), "");
        assert_eq!(placeholders(Backend::Sqlite, 1, 2, 2), "(?, ?), (?, ?)");
    }

    #[test]
    fn numbers_make_array_literals_that_read_back_exactly() {
        assert_eq!(pg_array([1i64, -2, 3]), "{1,-2,3}");
        assert_eq!(pg_array(Vec::<i64>::new()), "{}");
        let xs = [0.1f64, 1.0 / 3.0, -2.5e-300, 1e300, f64::MAX];
        let lit = pg_array(xs);
        let back: Vec<f64> = lit.trim_matches(['{', '}']).split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(back, xs, "floats survive the literal to the last bit");
    }

    #[test]
    fn backends_are_told_by_the_url() {
        assert_eq!(Backend::of("postgres://aros@127.0.0.1/aros"), Backend::Postgres);
        assert_eq!(Backend::of("postgresql://h/db"), Backend::Postgres);
        assert_eq!(Backend::of("./aros.db"), Backend::Sqlite);
        assert_eq!(Backend::of("sqlite://x.db"), Backend::Sqlite);
    }
}
