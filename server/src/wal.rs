//! SQLite's WAL checkpoints, off the telemetry writer's path.
//!
//! SQLite normally checkpoints inside the commit that takes the WAL past
//! `wal_autocheckpoint` pages: that commit copies every frame back into the
//! database file before it returns. That commit is the link writer's, so
//! every agent's ack waits for the copy. Our connections turn the automatic checkpoint off
//! (`PRAGMA wal_autocheckpoint = 0`, [`crate::db::connect`]) and this task
//! runs a `PASSIVE` checkpoint every [`PERIOD`] on a connection of its own
//! from the pool: it copies what no reader still needs, never waits for a
//! lock and never blocks a writer. A checkpoint that copied everything lets
//! the next write transaction start the WAL over, so the file stays the size
//! of about one period of writes.
//!
//! Should the WAL still grow past [`RESTART_FRAMES`] (a reader that never
//! lets go), a `RESTART` checkpoint waits for the readers and resets it.

use crate::db::Pool;
use std::time::Duration;

/// How often the WAL is checkpointed.
pub const PERIOD: Duration = Duration::from_secs(1);
/// WAL frames (pages) beyond which the checkpoint waits for readers: 256 MiB of 4 KiB pages.
pub const RESTART_FRAMES: i64 = 65_536;

/// Starts the checkpointer on an SQLite `pool` (inside a Tokio runtime).
pub fn start(pool: Pool) {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tick.tick().await;
            if pool.is_closed() {
                return;
            }
            match sqlx::query_as::<_, (i64, i64, i64)>("PRAGMA wal_checkpoint(PASSIVE)").fetch_one(&pool).await {
                Ok((_, log, _)) if log > RESTART_FRAMES => {
                    if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(RESTART)").execute(&pool).await {
                        eprintln!("aros-server: WAL checkpoint (restart) failed: {e}");
                    }
                }
                Ok(_) => {}
                Err(e) => eprintln!("aros-server: WAL checkpoint failed: {e}"),
            }
        }
    });
}
