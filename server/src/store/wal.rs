//! SQLite's WAL checkpoints, off the telemetry writer's path.
//!
//! SQLite normally checkpoints inside the commit that takes the WAL past
//! `wal_autocheckpoint` pages: that commit copies every frame back into the
//! database file before it returns. That commit is the link writer's, so
//! every agent's ack waits for the copy. Our connections turn the automatic checkpoint off
//! (`PRAGMA wal_autocheckpoint = 0`, [`crate::store::db::connect`]) and this task
//! runs a `PASSIVE` checkpoint every [`PERIOD`] on a connection of its own
//! from the pool: it copies what no reader still needs, never waits for a
//! lock and never blocks a writer. A checkpoint that copied everything lets
//! the next write transaction start the WAL over, so the file stays the size
//! of about one period of writes. Under a steady ingest the writer appends
//! while a pass copies (60–90 ms at 1000 agents), so one pass never copies
//! everything: the WAL grew by ~7000 frames a second to [`RESTART_FRAMES`]
//! and a `RESTART` stalled the writer every ~9 s. So each checkpoint makes
//! up to [`PASSES`] passes, each copying what the one before missed, until
//! one finds nothing new.
//!
//! Should the WAL still grow past [`RESTART_FRAMES`] (a reader that never
//! lets go), a `RESTART` checkpoint waits for the readers and resets it. A
//! WAL copied whole and larger than [`TRUNCATE_FRAMES`] is truncated, so a
//! burst (a compaction's vacuum, a flood) gives its disk back at once.

use crate::store::db::Pool;
use std::time::Duration;

/// How often the WAL is checkpointed.
pub const PERIOD: Duration = Duration::from_secs(1);
/// Passes of one checkpoint at most (see [`start`]).
pub const PASSES: usize = 8;
/// WAL frames beyond which a WAL that is copied whole is truncated at once:
/// the `journal_size_limit` of [`crate::store::db::connect`], 16 MiB of 4 KiB pages.
pub const TRUNCATE_FRAMES: i64 = 4096;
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
            // A pass copies the frames that were there when it began; the
            // writer appends meanwhile, so the WAL is whole in the file only
            // after a pass that finds nothing new, and only then does the
            // next write start it over. Later passes copy what the one
            // before missed: a few ms each.
            let mut seen = None;
            for _ in 0..PASSES {
                match sqlx::query_as::<_, (i64, i64, i64)>("PRAGMA wal_checkpoint(PASSIVE)").fetch_one(&pool).await {
                    Ok((_, log, _)) if log > RESTART_FRAMES => {
                        if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(RESTART)").execute(&pool).await {
                            tracing::warn!(error = %e, "WAL checkpoint (restart) failed");
                        }
                        break;
                    }
                    Ok((_, log, done)) => {
                        if log == done && log > TRUNCATE_FRAMES {
                            // Copied whole, and larger than the WAL may stay:
                            // a write would start it over and cut it back
                            // (`journal_size_limit`), but an idle database
                            // writes nothing, so cut it now.
                            if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&pool).await {
                                tracing::warn!(error = %e, "WAL checkpoint (truncate) failed");
                            }
                            break;
                        }
                        if log == done && seen == Some(log) {
                            break;
                        }
                        seen = Some(log);
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "WAL checkpoint failed");
                        break;
                    }
                }
            }
        }
    });
}
