//! The link's writer stores each (trial, seq) once and acknowledges a
//! high-water mark only over stored samples, whatever the order the
//! samples come in: on SQLite's log (before and after its tail is indexed,
//! `server/src/telemetry/rows.rs`) and under PostgreSQL's key
//! (`AROS_TEST_POSTGRES`, as `scripts/test.sh` runs it); and on
//! PostgreSQL, when the server drops the writer's connection.

#[path = "../../tests/common/mod.rs"]
mod common;

use aros_server::store::telemetry;

fn simulated() -> Vec<aros_agent::trial::TickRecord> {
    let p = aros_agent::orchard::Path::orchard(
        &aros_agent::orchard::Orchard::simcoe(),
        &aros_agent::orchard::PathSpec { target_duration: 30.0, ..Default::default() },
    );
    aros_agent::trial::run_trial_on(&aros_agent::trial::TrialConfig::default(), &p, &mut |_| {}).unwrap().records
}

/// A robot and its running trial: (robot id, trial id).
async fn running_trial(pool: &aros_server::store::db::Pool) -> (i64, i64) {
    let (rid, tids) = robot_with_trials(pool, &[("running", None)]).await;
    (rid, tids[0])
}

/// A robot and its trials of a path, each with its status and
/// `started_at`: (robot id, trial ids in order).
async fn robot_with_trials(pool: &aros_server::store::db::Pool, trials: &[(&str, Option<f64>)]) -> (i64, Vec<i64>) {
    let rid: i64 = sqlx::query_scalar("INSERT INTO robots (name, created_at) VALUES ('r', 0) RETURNING id").fetch_one(pool).await.unwrap();
    let pid: i64 = sqlx::query_scalar(
        "INSERT INTO paths (name, source, samples, duration_s, length_m, created_at) VALUES ('p', 'generated', '{}', 30, 1, 0) RETURNING id",
    )
    .fetch_one(pool)
    .await
    .unwrap();
    let mut tids = Vec::new();
    for (status, started_at) in trials {
        let tid: i64 = sqlx::query_scalar(
            "INSERT INTO trials (kind, robot_id, path_id, controller, params, config, status, started_at, sealed, created_at) \
             VALUES ('robot', $1, $2, 'pd', '{}', '{}', $3, $4, 0, 0) RETURNING id",
        )
        .bind(rid)
        .bind(pid)
        .bind(*status)
        .bind(*started_at)
        .fetch_one(pool)
        .await
        .unwrap();
        tids.push(tid);
    }
    (rid, tids)
}

/// A fleet's trials start together: 600 queued trials (more than one
/// statement's list on SQLite) get their first samples in the same
/// rounds, and each is `running` from then on, stamped when it started;
/// a running trial keeps its start, and a queued one sent an empty batch
/// stays queued. The oracle is each trial's stored row.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queued_trials_start_with_their_first_samples_together() {
    let dir = common::temp_dir("ingest-start");
    let db = aros_server::store::db::scratch_database(&dir.join("start.db")).await.unwrap();
    let pool = aros_server::store::db::connect(&db).await.unwrap();
    let mut specs = vec![("queued", None); 600];
    specs.push(("running", Some(5.0)));
    specs.push(("queued", None));
    let (rid, tids) = robot_with_trials(&pool, &specs).await;
    let records = simulated();
    let before = aros_server::store::db::now();
    let ingest = aros_server::store::ingest::Ingest::start(pool.clone(), tokio::sync::broadcast::channel(16).0);
    // The write lock held while they are queued: the writer takes the
    // empty batch, blocks on the lock, and then takes all the others in
    // one round.
    let lock = aros_server::store::db::begin_write(&pool).await.unwrap();
    let (&last, firsts) = tids.split_last().unwrap();
    let mut pending = vec![ingest.submit(rid, last, vec![]).await.unwrap()];
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    for &tid in firsts {
        pending.push(ingest.submit(rid, tid, vec![(0, records[0].t, telemetry::row::encode(&records[0]))]).await.unwrap());
    }
    lock.rollback().await.unwrap();
    for p in pending {
        p.answer().await.unwrap();
    }
    for (i, &tid) in tids.iter().enumerate() {
        let (status, started_at): (String, Option<f64>) =
            sqlx::query_as("SELECT status, started_at FROM trials WHERE id = $1").bind(tid).fetch_one(&pool).await.unwrap();
        match i {
            600 => assert_eq!((status.as_str(), started_at), ("running", Some(5.0)), "a running trial's start moved"),
            601 => assert_eq!((status.as_str(), started_at), ("queued", None), "an empty batch started trial {tid}"),
            _ => {
                assert_eq!(status, "running", "queued trial {tid} (#{i}) did not start with its first samples");
                assert!(started_at.is_some_and(|t| t >= before), "trial {tid} (#{i}) started at {started_at:?}, before the test ({before})");
            }
        }
    }
}

/// Resends, duplicates in one batch, samples ahead of a gap and the gap
/// filled late; the oracle is the set of seqs sent.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_writer_stores_every_sample_once_whatever_the_order() {
    let dir = common::temp_dir("ingest-once");
    let db = aros_server::store::db::scratch_database(&dir.join("once.db")).await.unwrap();
    let pool = aros_server::store::db::connect(&db).await.unwrap();
    let records = simulated();
    let n = 400usize.min(records.len());
    let (rid, tid) = running_trial(&pool).await;
    let ingest = aros_server::store::ingest::Ingest::start(pool.clone(), tokio::sync::broadcast::channel(16).0);
    let row = |s: usize| (s as i64, records[s].t, aros_server::store::telemetry::row::encode(&records[s]));
    // A deterministic shuffle of batches (xorshift).
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut sent = std::collections::BTreeSet::new();
    let mut mark: Option<i64> = None;
    let mut s = 0usize;
    while s < n {
        // Mostly a 25 Hz agent's few samples (left to SQLite's tail),
        // now and then a burst (indexed at once: `rows::INDEX_AT_ONCE`).
        let len = if next() % 7 == 0 { 12 + (next() % 20) as usize } else { 1 + (next() % 6) as usize };
        let mut batch: Vec<usize> = (s..(s + len).min(n)).collect();
        match next() % 5 {
            0 if s > 10 => batch.extend((s - 10)..(s - 5)),      // a resend of stored ones
            1 => batch.extend(batch.clone()),                    // each twice in one batch
            2 if s + 40 < n => batch.extend((s + 30)..(s + 33)), // ahead of a gap
            _ => {}
        }
        sent.extend(batch.iter().copied());
        let answer = ingest.submit(rid, tid, batch.iter().map(|&q| row(q)).collect()).await.unwrap().answer().await.unwrap();
        // The mark only grows, and every seq up to it was sent.
        assert!(answer >= mark, "the mark went back from {mark:?} to {answer:?}");
        if let Some(m) = answer {
            assert!((0..=m).all(|q| sent.contains(&(q as usize))), "mark {m} covers a seq never sent");
        }
        mark = answer;
        s += len;
        if next() % 50 == 0 {
            // Long enough for the writer to index SQLite's tail.
            tokio::time::sleep(telemetry::rows::INDEX_PERIOD + std::time::Duration::from_millis(200)).await;
        }
    }
    assert_eq!(mark, Some(n as i64 - 1));
    // On SQLite the writer indexes the whole tail by itself, within a
    // period or two (a bounded wait).
    if aros_server::store::db::Backend::of_pool(&pool) == aros_server::store::db::Backend::Sqlite {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        loop {
            let (upto, last, indexed): (i64, i64, i64) = sqlx::query_as(
                "SELECT (SELECT upto FROM telemetry_indexed), (SELECT MAX(id) FROM telemetry), (SELECT COUNT(*) FROM telemetry_index WHERE trial_id = $1)",
            )
            .bind(tid)
            .fetch_one(&pool)
            .await
            .unwrap();
            if upto == last && indexed == n as i64 {
                break;
            }
            assert!(std::time::Instant::now() < deadline, "the writer indexed up to row {upto} of {last}, {indexed} of {n} samples");
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
    }
    let check = |got: Vec<(i64, aros_agent::trial::TickRecord)>| {
        assert_eq!(got.len(), n, "stored {} samples of {n}", got.len());
        for (i, (seq, r)) in got.iter().enumerate() {
            assert_eq!(*seq, i as i64);
            assert_eq!(serde_json::to_string(r).unwrap(), serde_json::to_string(&records[i]).unwrap(), "sample {i}");
        }
    };
    check(telemetry::load(&pool, tid).await.unwrap());
    assert_eq!(telemetry::count(&pool, tid).await.unwrap() as usize, n);
    // Once the whole tail is indexed, the same.
    let mut conn = pool.acquire().await.unwrap();
    telemetry::rows::TailIndexing::run(&mut conn).await.unwrap();
    drop(conn);
    check(telemetry::load(&pool, tid).await.unwrap());
    assert_eq!(telemetry::count(&pool, tid).await.unwrap() as usize, n);
    // A resend of everything stores nothing more.
    let again = ingest.submit(rid, tid, (0..n).map(row).collect()).await.unwrap().answer().await.unwrap();
    assert_eq!(again, Some(n as i64 - 1));
    assert_eq!(telemetry::count(&pool, tid).await.unwrap() as usize, n);
    check(telemetry::load(&pool, tid).await.unwrap());
}

/// The writer keeps its connection from round to round; when PostgreSQL
/// drops it (a restart, an administrator's `pg_terminate_backend`), the
/// round on it fails with an error the agent sees, the writer takes a new
/// connection, and the resend stores everything once (PostgreSQL only:
/// SQLite's file has no server to drop a connection).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_writer_recovers_when_the_database_drops_its_connection() {
    let dir = common::temp_dir("ingest-reconnect");
    let db = aros_server::store::db::scratch_database(&dir.join("reconnect.db")).await.unwrap();
    let pool = aros_server::store::db::connect(&db).await.unwrap();
    if aros_server::store::db::Backend::of_pool(&pool) != aros_server::store::db::Backend::Postgres {
        eprintln!("SQLite: no server connection to drop; runs with AROS_TEST_POSTGRES");
        return;
    }
    let records = simulated();
    let (rid, tid) = running_trial(&pool).await;
    let ingest = aros_server::store::ingest::Ingest::start(pool.clone(), tokio::sync::broadcast::channel(16).0);
    let row = |s: usize| (s as i64, records[s].t, aros_server::store::telemetry::row::encode(&records[s]));
    let (batches, per) = (12usize, 10usize);
    let mut errors = 0;
    for b in 0..batches {
        if b == 4 || b == 8 {
            // Every other connection to the database, the writer's among them.
            let killed: i64 = sqlx::query_scalar(
                "SELECT COUNT(*) FROM (SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = current_database() AND pid <> pg_backend_pid()) AS k",
            )
            .fetch_one(&pool)
            .await
            .unwrap();
            assert!(killed >= 1, "no connection to drop");
        }
        let batch: Vec<_> = (b * per..(b + 1) * per).map(row).collect();
        // An agent resends what was not acknowledged (bounded here).
        let mut answer = None;
        for _ in 0..5 {
            match ingest.submit(rid, tid, batch.clone()).await.unwrap().answer().await {
                Ok(a) => {
                    answer = Some(a);
                    break;
                }
                Err(e) => {
                    assert!(matches!(e, aros_server::store::ingest::IngestError::Storage(_)), "{e}");
                    errors += 1;
                }
            }
        }
        assert_eq!(answer, Some(Some(((b + 1) * per) as i64 - 1)), "batch {b} never acknowledged in 5 tries");
    }
    assert!(errors <= 4, "{errors} failed rounds for two dropped connections");
    assert_eq!(telemetry::count(&pool, tid).await.unwrap() as usize, batches * per);
}

/// On PostgreSQL the writer inserts the rows that continue a trial's mark
/// without the key's conflict check; rows it took for new that another
/// replica's writer stored meanwhile still go in once (the insert falls
/// back to the checked one). The oracle is the count of stored rows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rows_taken_for_new_that_are_stored_go_in_once() {
    let dir = common::temp_dir("ingest-new");
    let db = aros_server::store::db::scratch_database(&dir.join("new.db")).await.unwrap();
    if aros_server::store::db::Backend::of(&db) != aros_server::store::db::Backend::Postgres {
        return; // SQLite has one writer: its new rows are new.
    }
    let pool = aros_server::store::db::connect(&db).await.unwrap();
    let (_, tid) = running_trial(&pool).await;
    let records = simulated();
    let bytes: Vec<Vec<u8>> = records.iter().take(8).map(telemetry::row::encode).collect();
    let rows = |seqs: std::ops::Range<usize>| seqs.map(|s| (tid, s as i64, records[s].t, bytes[s].as_slice())).collect::<Vec<_>>();
    for seqs in [0..5, 3..8] {
        let mut tx = aros_server::store::db::begin_write(&pool).await.unwrap();
        telemetry::rows::insert_new(&mut tx, &rows(seqs.clone()), 1).await.unwrap_or_else(|e| panic!("rows {seqs:?}: {e}"));
        tx.commit().await.unwrap();
    }
    assert_eq!(telemetry::count(&pool, tid).await.unwrap(), 8, "seqs 0..8, each once");
}
