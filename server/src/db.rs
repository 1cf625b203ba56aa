//! The database: SQLite in WAL mode, migrations applied at start.

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::SqlitePool;
use std::str::FromStr;
use std::time::Duration;

/// Opens (creating if needed) the database file and migrates it.
pub async fn connect(path: &str) -> Result<SqlitePool, String> {
    let opts = SqliteConnectOptions::from_str(&format!("sqlite://{path}"))
        .map_err(|e| format!("invalid database path `{path}`: {e}"))?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(5))
        // Telemetry of many concurrent trials touches many pages per
        // commit: a 64 MiB page cache per connection, reads through mmap,
        // and checkpoints every 8192 pages (32 MiB of WAL) instead of 1000,
        // so a page rewritten by successive rounds is checkpointed once.
        .pragma("cache_size", "-65536")
        .pragma("mmap_size", "268435456")
        .pragma("wal_autocheckpoint", "8192");
    let pool = SqlitePoolOptions::new().max_connections(8).connect_with(opts).await.map_err(|e| format!("cannot open database `{path}`: {e}"))?;
    sqlx::migrate!("../migrations").run(&pool).await.map_err(|e| format!("cannot migrate database `{path}`: {e}"))?;
    Ok(pool)
}

/// Seconds since the UNIX epoch.
pub fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}
