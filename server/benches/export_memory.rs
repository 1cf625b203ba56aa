//! The MCAP export's memory against the trial's length: a synthetic sealed
//! trial of 1 h, 5 h and 10 h (25 Hz samples with a simulated robot's raw
//! inputs, as an onboard agent stores them, compacted into blocks) in a
//! scratch SQLite database, each exported with `export_stored` (the route
//! `GET /api/v1/trials/{id}/telemetry?format=mcap` runs), in this process.
//! During each export a thread samples the process's anonymous resident
//! memory (`RssAnon`, the heap: what the export allocates) every 5 ms and
//! keeps its peak; the peak resident set (`VmHWM`, reset before each
//! export by `5` into `/proc/self/clear_refs`) also counts the database
//! pages SQLite reads through its memory map (`mmap_size`, 256 MiB) and
//! its page cache, which the kernel may take back and which are bounded by
//! those settings, not by the trial. Prints, per length, samples, file
//! size, export time and both peaks, then the ratios of the export's heap
//! growth (its peak over what the process held before it; memory that grew
//! with the trial would double from 5 h to 10 h). The heap includes
//! SQLite's page cache (`cache_size`, 64 MiB per connection), which fills
//! as the trial's blocks are read and then stays, so each export starts
//! above the one before.
//!
//! ```sh
//! cargo bench -p aros-server --bench export_memory
//! ```

use aros_agent::orchard::Path;
use aros_agent::trial::{TrialConfig, TrialRunner};
use aros_server::store::telemetry::block;
use std::time::Instant;

fn status_kb(key: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines().find(|l| l.starts_with(key)).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok()).unwrap_or(0)
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(run());
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let pool = aros_server::store::db::connect(dir.path().join("export.db").to_str().unwrap()).await.unwrap();
    // One minute of a simulated robot's records and raw inputs, repeated.
    let cfg = TrialConfig::default();
    let path = std::sync::Arc::new(Path::orchard(&cfg.orchard, &cfg.path));
    let mut runner = TrialRunner::new(cfg, path).unwrap();
    runner.record_inputs();
    runner.advance_to(60.0);
    let records = runner.records().to_vec();
    let mut inputs: Vec<Option<Vec<u8>>> = vec![None; records.len()];
    for (i, list) in runner.take_inputs() {
        inputs[i] = Some(serde_json::to_vec(&list).unwrap());
    }
    let (path_id,): (i64,) = sqlx::query_as("INSERT INTO paths (name, source, samples, duration_s, length_m, created_at) VALUES ('bench', 'generated', '{\"samples\": [], \"segments\": []}', 0, 0, 0) RETURNING id")
        .fetch_one(&pool)
        .await
        .unwrap();
    let mut peaks = Vec::new();
    for hours in [1.0f64, 5.0, 10.0] {
        let n = (hours * 3600.0 * 25.0) as usize;
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO trials (kind, path_id, controller, params, config, status, created_at, started_at) VALUES ('simulation', $1, 'pd', '{}', '{}', 'completed', 0, 1.7e9) RETURNING id",
        )
        .bind(path_id)
        .fetch_one(&pool)
        .await
        .unwrap();
        for first in (0..n).step_by(block::BLOCK_SAMPLES) {
            let k = block::BLOCK_SAMPLES.min(n - first);
            let recs: Vec<_> = (first..first + k)
                .map(|i| {
                    let mut r = records[i % records.len()];
                    r.t = i as f64 * 0.04;
                    r.reference.t = r.t;
                    r
                })
                .collect();
            let ins: Vec<Option<&[u8]>> = (first..first + k).map(|i| inputs[i % records.len()].as_deref()).collect();
            sqlx::query("INSERT INTO telemetry_blocks (trial_id, first_seq, samples, bytes) VALUES ($1, $2, $3, $4)")
                .bind(id)
                .bind(first as i64)
                .bind(k as i64)
                .bind(block::encode_with(&recs, &ins))
                .execute(&pool)
                .await
                .unwrap();
        }
        let info = aros_server::store::mcap_export::ExportInfo::default();
        let _ = std::fs::write("/proc/self/clear_refs", "5");
        let before = status_kb("VmRSS:");
        let anon_before = status_kb("RssAnon:");
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let sampler = {
            let done = done.clone();
            std::thread::spawn(move || {
                let mut max = 0;
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    max = max.max(status_kb("RssAnon:"));
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                max
            })
        };
        let t0 = Instant::now();
        let p = pool.clone();
        let file = tokio::task::spawn_blocking(move || aros_server::store::mcap_export::export_stored(&p, id, 1.7e9, info)).await.unwrap().unwrap();
        let secs = t0.elapsed().as_secs_f64();
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let anon = sampler.join().unwrap();
        let peak = status_kb("VmHWM:");
        let size = file.metadata().unwrap().len();
        println!(
            "{hours:>4} h: {n:>7} samples, MCAP {:>6.1} MB in {secs:>5.1} s; heap peak {:>6.1} MB ({:>+6.1} MB over the {:.1} MB before); peak RSS {:>6.1} MB ({:.1} MB before)",
            size as f64 / 1e6,
            anon as f64 / 1024.0,
            (anon as f64 - anon_before as f64) / 1024.0,
            anon_before as f64 / 1024.0,
            peak as f64 / 1024.0,
            before as f64 / 1024.0
        );
        peaks.push(anon as f64 - anon_before as f64);
    }
    println!("the export's heap growth, 5 h / 1 h: {:.2}; 10 h / 5 h: {:.2}", peaks[1] / peaks[0], peaks[2] / peaks[1]);
}
