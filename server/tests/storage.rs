//! Compact telemetry storage: an existing database's JSON rows become
//! blocks at start, nothing is lost or changed, readers never see a
//! half-compacted trial, and the file shrinks.

#[path = "../../tests/common/mod.rs"]
mod common;

use aros_server::store::telemetry;

fn config(dir: &std::path::Path) -> aros_server::config::Config {
    common::config(dir, "aros_op_storage_test")
}

/// A real simulated trial's records and a trial row (sealed or not) that
/// holds them as JSON rows, as every database before blocks stored them.
async fn trial_with_rows(pool: &aros_server::store::db::Pool, records: &[aros_agent::trial::TickRecord], sealed: bool) -> i64 {
    let pid = sqlx::query_scalar::<_, i64>(
        "INSERT INTO paths (name, source, samples, duration_s, length_m, created_at) VALUES ('p', 'generated', '{}', 30, 1, 0) RETURNING id",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    let id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO trials (kind, path_id, controller, params, config, status, sealed, created_at) VALUES ('simulation', $1, 'pd', '{}', '{}', 'completed', $2, 0) RETURNING id",
    )
    .bind(pid)
    .bind(false)
    .fetch_one(pool)
    .await
    .unwrap();
    sqlx::query("INSERT INTO trial_marks (trial_id, high_water) VALUES ($1, $2)").bind(id).bind(records.len() as i64 - 1).execute(pool).await.unwrap();
    for (seq, r) in records.iter().enumerate() {
        sqlx::query("INSERT INTO telemetry (trial_id, seq, t, sample) VALUES ($1, $2, $3, $4)")
            .bind(id)
            .bind(seq as i64)
            .bind(r.t)
            .bind(serde_json::to_string(r).unwrap())
            .execute(pool)
            .await
            .unwrap();
    }
    // Sealed only once every row is in, as the link seals a trial: a
    // compactor running meanwhile must not see a sealed trial half stored.
    sqlx::query("UPDATE trials SET sealed = $1 WHERE id = $2").bind(sealed).bind(id).execute(pool).await.unwrap();
    id
}

fn simulated() -> Vec<aros_agent::trial::TickRecord> {
    let p = aros_agent::orchard::Path::orchard(
        &aros_agent::orchard::Orchard::simcoe(),
        &aros_agent::orchard::PathSpec { target_duration: 120.0, ..Default::default() },
    );
    aros_agent::trial::run_trial_on(&aros_agent::trial::TrialConfig::default(), &p, &mut |_| {}).unwrap().records
}

async fn compacted(pool: &aros_server::store::db::Pool, id: i64) -> bool {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let (c,): (i64,) = sqlx::query_as("SELECT compacted FROM trials WHERE id = $1").bind(id).fetch_one(pool).await.unwrap();
        if c != 0 || std::time::Instant::now() > deadline {
            return c != 0;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

async fn used_bytes(pool: &aros_server::store::db::Pool) -> i64 {
    sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(pool).await.unwrap();
    let (pages,): (i64,) = sqlx::query_as("PRAGMA page_count").fetch_one(pool).await.unwrap();
    let (free,): (i64,) = sqlx::query_as("PRAGMA freelist_count").fetch_one(pool).await.unwrap();
    let (size,): (i64,) = sqlx::query_as("PRAGMA page_size").fetch_one(pool).await.unwrap();
    (pages - free) * size
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_existing_databases_rows_become_blocks_at_start_and_nothing_changes() {
    let dir = common::temp_dir("storage");
    let records = simulated();
    let n = records.len();
    // The old database: migrations applied, JSON rows, no server running.
    let (sealed, open, before_bytes) = {
        let pool = aros_server::store::db::connect(&config(&dir).db).await.unwrap();
        let sealed = trial_with_rows(&pool, &records, true).await;
        let open = trial_with_rows(&pool, &records[..500], false).await;
        let b = used_bytes(&pool).await;
        pool.close().await;
        (sealed, open, b)
    };
    // The server starts: its compactor converts the sealed trial.
    let (_, _, st) = aros_server::build_app(&config(&dir)).await.unwrap();
    let expected: Vec<String> = records.iter().map(|r| serde_json::to_string(r).unwrap()).collect();
    // Readers during the compaction always see every sample once, in order.
    let mut reads = 0;
    while !compacted(&st.pool, sealed).await || reads == 0 {
        let got = telemetry::load(&st.pool, sealed).await.unwrap();
        assert_eq!(got.len(), n, "read {reads}: a reader saw {} of {n} samples", got.len());
        assert!(got.iter().enumerate().all(|(i, (seq, _))| *seq == i as i64), "read {reads}: seqs out of order");
        reads += 1;
        if reads > 200 {
            break;
        }
    }
    assert!(compacted(&st.pool, sealed).await, "the sealed trial was not compacted within 20 s");
    let got = telemetry::load(&st.pool, sealed).await.unwrap();
    let got: Vec<String> = got.iter().map(|(_, r)| serde_json::to_string(r).unwrap()).collect();
    assert!(got == expected, "compaction changed a sample");
    assert_eq!(telemetry::count(&st.pool, sealed).await.unwrap() as usize, n);
    let (rows,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM telemetry WHERE trial_id = $1").bind(sealed).fetch_one(&st.pool).await.unwrap();
    assert_eq!(rows, 0, "rows left after compaction");
    // The running trial keeps its rows: it may still take samples.
    let (rows,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM telemetry WHERE trial_id = $1").bind(open).fetch_one(&st.pool).await.unwrap();
    assert_eq!(rows, 500);
    // Compact: under 100 bytes a sample in the blocks, and the pages in use shrink.
    let (block_bytes,): (i64,) =
        sqlx::query_as("SELECT SUM(LENGTH(bytes)) FROM telemetry_blocks WHERE trial_id = $1").bind(sealed).fetch_one(&st.pool).await.unwrap();
    let per = block_bytes as f64 / n as f64;
    assert!(per < 100.0, "{per:.1} bytes a sample");
    let after_bytes = used_bytes(&st.pool).await;
    eprintln!("{n} samples: {per:.1} bytes a sample in blocks; pages in use {before_bytes} -> {after_bytes} bytes");
    assert!(after_bytes < before_bytes * 2 / 3, "pages in use {before_bytes} -> {after_bytes}");
    // The CSV reads the blocks.
    let csv_rows = aros_server::store::telemetry::load(&st.pool, sealed).await.unwrap().len();
    assert_eq!(csv_rows, n);
}

/// A damaged block is a clear error naming the trial and the block, never
/// a panic or a silent gap.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_damaged_block_is_named() {
    let dir = common::temp_dir("storage-damaged");
    let (_, _, st) = aros_server::build_app(&config(&dir)).await.unwrap();
    let records = simulated();
    let id = trial_with_rows(&st.pool, &records[..1500], true).await;
    st.compactor.wake();
    assert!(compacted(&st.pool, id).await);
    sqlx::query("UPDATE telemetry_blocks SET bytes = X'00010203' WHERE trial_id = $1 AND first_seq = 1000").bind(id).execute(&st.pool).await.unwrap();
    let e = telemetry::load(&st.pool, id).await.unwrap_err().to_string();
    assert!(e.contains(&format!("trial {id}")) && e.contains("seq 1000"), "{e}");
}

/// Migrations 0006 and 0007 rebuild SQLite's `telemetry` as a log in
/// arrival order with its per-trial index kept beside it. A database from
/// before them keeps every row of its running trial, bit for bit, all of
/// them indexed, and the ingest still stores a sample once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_from_before_0006_keeps_its_running_trials_rows_exactly_once() {
    let dir = common::temp_dir("storage-0006");
    let records = simulated();
    let records = &records[..300];
    // SQLite's migration, so a SQLite file whatever the test pass.
    let file = dir.join("before-0006.db");
    let db = file.to_string_lossy().into_owned();
    {
        // The database as 0001–0005 left it: a clustered WITHOUT ROWID table.
        let opts = sqlx::sqlite::SqliteConnectOptions::new().filename(&file).create_if_missing(true);
        let pool = sqlx::sqlite::SqlitePoolOptions::new().max_connections(1).connect_with(opts).await.unwrap();
        let mut before = sqlx::migrate!("../migrations/sqlite");
        before.migrations = before.migrations.iter().filter(|m| m.version <= 5).cloned().collect::<Vec<_>>().into();
        before.run(&pool).await.unwrap();
        let (ddl,): (String,) = sqlx::query_as("SELECT sql FROM sqlite_master WHERE name = 'telemetry'").fetch_one(&pool).await.unwrap();
        assert!(ddl.contains("WITHOUT ROWID"), "{ddl}");
        let pid: i64 = sqlx::query_scalar(
            "INSERT INTO paths (name, source, samples, duration_s, length_m, created_at) VALUES ('p', 'generated', '{}', 30, 1, 0) RETURNING id",
        )
        .fetch_one(&pool)
        .await
        .unwrap();
        sqlx::query("INSERT INTO trials (id, kind, path_id, controller, params, config, status, sealed, high_water, created_at) VALUES (7, 'simulation', ?, 'pd', '{}', '{}', 'running', 0, ?, 0)")
            .bind(pid)
            .bind(records.len() as i64 - 1)
            .execute(&pool)
            .await
            .unwrap();
        for (seq, r) in records.iter().enumerate() {
            sqlx::query("INSERT INTO telemetry (trial_id, seq, t, sample) VALUES (7, ?, ?, ?)")
                .bind(seq as i64)
                .bind(r.t)
                .bind(serde_json::to_string(r).unwrap())
                .execute(&pool)
                .await
                .unwrap();
        }
        pool.close().await;
    }
    let pool = aros_server::store::db::connect(&db).await.unwrap();
    let (ddl,): (String,) = sqlx::query_as("SELECT sql FROM sqlite_master WHERE name = 'telemetry'").fetch_one(&pool).await.unwrap();
    assert!(!ddl.contains("WITHOUT ROWID") && ddl.contains("AUTOINCREMENT") && !ddl.contains("UNIQUE"), "{ddl}");
    let (indexed,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM telemetry_index WHERE trial_id = 7").fetch_one(&pool).await.unwrap();
    assert_eq!(indexed as usize, records.len(), "every migrated row is indexed");
    let (mark,): (i64,) = sqlx::query_as("SELECT high_water FROM trial_marks WHERE trial_id = 7").fetch_one(&pool).await.unwrap();
    assert_eq!(mark, records.len() as i64 - 1, "the high-water mark moved to trial_marks");
    let got = telemetry::load(&pool, 7).await.unwrap();
    assert_eq!(got.len(), records.len(), "rows lost by the migration");
    for (i, (seq, r)) in got.iter().enumerate() {
        assert_eq!(*seq, i as i64);
        assert_eq!(serde_json::to_string(r).unwrap(), serde_json::to_string(&records[i]).unwrap(), "sample {i} changed");
    }
    // Exactly once: a resend of a migrated sample through the ingest's
    // checked insert is skipped; the next sample, stored in today's binary
    // row, reads back beside the JSON rows.
    let all = simulated();
    let mut conn = pool.acquire().await.unwrap();
    for seq in [3, records.len()] {
        let row = telemetry::row::encode(&all[seq]);
        telemetry::rows::insert_checked(&mut conn, &[(7, seq as i64, all[seq].t, row.as_slice())]).await.unwrap();
    }
    drop(conn);
    assert_eq!(telemetry::count(&pool, 7).await.unwrap() as usize, records.len() + 1);
    let got = telemetry::load(&pool, 7).await.unwrap();
    let (seq, last) = got.last().unwrap();
    assert_eq!((*seq as usize, serde_json::to_string(last).unwrap()), (records.len(), serde_json::to_string(&all[records.len()]).unwrap()));
    pool.close().await;
}
