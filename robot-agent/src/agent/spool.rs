//! The telemetry spool: every sample of every trial until the server has
//! acknowledged it, in memory and, with a directory, on disk, so a
//! restarted agent resends what was never stored.
//!
//! On disk, per trial: `trial-{id}.jsonl` (one [`Sample`] per line),
//! `trial-{id}.ack` (the acknowledged seq), `trial-{id}.end` (the end
//! report) and `trial-{id}.start` (what the trial needs to be resumed).
//!
//! **Group commit.** [`Spool::push`] buffers; [`Spool::commit`] writes the
//! buffer and `fsync`s it, and the onboard loop commits at least every
//! [`COMMIT_INTERVAL`]. Only committed samples are sent, so the server never
//! holds a sample that a power cut could take from the spool. Every write
//! error is returned: the onboard loop stops the trial safely on one.
//!
//! Bounded: beyond `capacity` unacknowledged samples the agent refuses to
//! start new trials rather than drop data.

use crate::link::{Sample, TrialReport};
use crate::record::TickRecord;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Duration;

/// The longest a pushed sample waits for its `fsync`.
pub const COMMIT_INTERVAL: Duration = Duration::from_millis(100);

#[derive(Debug, Default)]
struct TrialSpool {
    samples: Vec<Sample>,
    next_seq: u64,
    /// Samples with seq below this are on disk (fsynced).
    committed: u64,
    acked: Option<u64>,
    sent_upto: Option<u64>,
    report: Option<TrialReport>,
    report_sent: bool,
    /// The trial's start, as saved by [`Spool::begin`], for resuming it.
    start: Option<String>,
    writer: Option<BufWriter<File>>,
    /// Its file could not be written: kept (and sent) from memory only.
    memory_only: bool,
}

#[derive(Debug, Default)]
pub struct Spool {
    dir: Option<PathBuf>,
    trials: BTreeMap<i64, TrialSpool>,
    pub capacity: usize,
}

/// A trial the spool holds that has no end: the agent stopped mid-run.
#[derive(Debug, Clone, PartialEq)]
pub struct Orphan {
    pub trial_id: i64,
    /// Samples spooled (seq 0..samples).
    pub samples: u64,
    /// The saved start, if any.
    pub start: Option<String>,
}

impl Spool {
    /// Opens the spool, reloading unacknowledged samples from `dir`. A torn
    /// last line (the agent died mid-write) is dropped; so is anything after
    /// a gap, since samples are written in order.
    pub fn open(dir: Option<PathBuf>, capacity: usize) -> std::io::Result<Self> {
        let mut s = Self { dir: dir.clone(), trials: BTreeMap::new(), capacity };
        let Some(d) = &dir else {
            return Ok(s);
        };
        std::fs::create_dir_all(d)?;
        let mut ids = Vec::new();
        for e in std::fs::read_dir(d)? {
            let p = e?.path();
            let id = p
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix("trial-"))
                .and_then(|n| n.split_once('.'))
                .and_then(|(n, _)| n.parse::<i64>().ok());
            if let Some(id) = id.filter(|id| !ids.contains(id)) {
                ids.push(id);
            }
        }
        for id in ids {
            // Only regular files: a device or a directory under a spool name is not a spool.
            let read = |ext: &str| {
                let p = d.join(format!("trial-{id}.{ext}"));
                std::fs::metadata(&p).ok().filter(|m| m.is_file()).and_then(|_| std::fs::read_to_string(p).ok())
            };
            let acked = read("ack").and_then(|t| t.trim().parse::<u64>().ok());
            let report = read("end").and_then(|t| serde_json::from_str(&t).ok());
            let start = read("start");
            let mut t = TrialSpool { acked, sent_upto: acked, report, start, ..Default::default() };
            for line in read("jsonl").unwrap_or_default().lines() {
                let Ok(sm) = serde_json::from_str::<Sample>(line) else { break };
                if sm.seq != t.next_seq {
                    break;
                }
                t.next_seq += 1;
                if acked.is_none_or(|a| sm.seq > a) {
                    t.samples.push(sm);
                }
            }
            t.next_seq = t.next_seq.max(acked.map_or(0, |a| a + 1));
            t.committed = t.next_seq;
            s.trials.insert(id, t);
        }
        Ok(s)
    }

    fn file(&self, id: i64, ext: &str) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(format!("trial-{id}.{ext}")))
    }

    pub fn pending(&self) -> usize {
        self.trials.values().map(|t| t.samples.len()).sum()
    }

    pub fn has_room(&self) -> bool {
        self.pending() < self.capacity
    }

    /// Every trial the spool holds, for the server's reconciliation.
    pub fn held(&self) -> Vec<i64> {
        self.trials.keys().copied().collect()
    }

    /// Trials with no end report: the agent stopped while they ran.
    pub fn orphans(&self) -> Vec<Orphan> {
        self.trials.iter().filter(|(_, t)| t.report.is_none()).map(|(&id, t)| Orphan { trial_id: id, samples: t.next_seq, start: t.start.clone() }).collect()
    }

    /// Records that a trial starts, with what resuming it needs (`start`).
    pub fn begin(&mut self, trial_id: i64, start: String) -> std::io::Result<()> {
        let path = self.file(trial_id, "start");
        let t = self.trials.entry(trial_id).or_default();
        t.start = Some(start.clone());
        if let Some(p) = path {
            write_synced(&p, start.as_bytes())?;
        }
        Ok(())
    }

    /// Appends a record of `trial_id` (buffered until [`Self::commit`]);
    /// returns its seq. The record is always kept: when its file cannot be
    /// written the trial goes on in memory and the error is returned.
    pub fn push(&mut self, trial_id: i64, record: TickRecord) -> std::io::Result<u64> {
        self.push_with(trial_id, record, Vec::new())
    }

    /// [`Self::push`], with the raw inputs of the record's tick.
    pub fn push_with(&mut self, trial_id: i64, record: TickRecord, inputs: Vec<crate::raw_input::RawInput>) -> std::io::Result<u64> {
        let path = self.file(trial_id, "jsonl");
        let t = self.trials.entry(trial_id).or_default();
        let s = Sample { seq: t.next_seq, record, inputs };
        let mut written = Ok(());
        if let Some(p) = path.filter(|_| !t.memory_only) {
            written = (|| {
                if t.writer.is_none() {
                    t.writer = Some(BufWriter::new(std::fs::OpenOptions::new().create(true).append(true).open(p)?));
                }
                let w = t.writer.as_mut().expect("writer");
                serde_json::to_writer(&mut *w, &s).map_err(std::io::Error::other)?;
                w.write_all(b"\n")
            })();
            if written.is_err() {
                t.writer = None;
                t.memory_only = true;
            }
        }
        t.next_seq += 1;
        if self.dir.is_none() || t.memory_only {
            t.committed = t.next_seq;
        }
        let seq = s.seq;
        t.samples.push(s);
        written.map(|_| seq)
    }

    /// Writes and `fsync`s every buffered sample; they may then be sent.
    /// A trial whose file cannot be written is kept in memory from then on,
    /// so what it holds still reaches the server, and the first error is
    /// returned (the onboard loop then stops the trial).
    pub fn commit(&mut self) -> std::io::Result<()> {
        let mut first = Ok(());
        for t in self.trials.values_mut() {
            if t.committed == t.next_seq {
                continue;
            }
            if let Some(w) = t.writer.as_mut() {
                if let Err(e) = w.flush().and_then(|_| w.get_ref().sync_data()) {
                    t.writer = None;
                    t.memory_only = true;
                    if first.is_ok() {
                        first = Err(e);
                    }
                }
            }
            t.committed = t.next_seq;
        }
        first
    }

    /// Records the end of a trial (committing its samples first); it is
    /// resent until the server acknowledges every sample. The report is kept
    /// in memory even when writing it fails.
    pub fn end(&mut self, report: TrialReport) -> std::io::Result<()> {
        let path = self.file(report.trial_id, "end");
        let text = serde_json::to_string(&report).unwrap_or_default();
        let t = self.trials.entry(report.trial_id).or_default();
        t.report = Some(report);
        t.report_sent = false;
        let committed = self.commit();
        if let Some(p) = path {
            write_synced(&p, text.as_bytes())?;
        }
        committed
    }

    pub fn total(&self, trial_id: i64) -> u64 {
        self.trials.get(&trial_id).map(|t| t.next_seq).unwrap_or(0)
    }

    /// The server stored everything up to `upto`. An ack beyond what this
    /// spool ever wrote is ignored: it cannot be about these samples.
    pub fn ack(&mut self, trial_id: i64, upto: u64) -> std::io::Result<()> {
        let ack_file = self.file(trial_id, "ack");
        let Some(t) = self.trials.get_mut(&trial_id) else {
            return Ok(());
        };
        if t.acked.is_some_and(|a| a >= upto) || upto >= t.committed {
            return Ok(());
        }
        t.acked = Some(upto);
        t.samples.retain(|s| s.seq > upto);
        if let Some(p) = ack_file {
            std::fs::write(p, upto.to_string())?;
        }
        Ok(())
    }

    /// The server holds the trial's end and every sample (`ended`): the
    /// trial and its files go. Only a trial whose end report exists can go,
    /// so a stray message cannot drop a running trial.
    pub fn finish(&mut self, trial_id: i64) {
        if self.trials.get(&trial_id).is_none_or(|t| t.report.is_none()) {
            return;
        }
        self.trials.remove(&trial_id);
        for ext in ["jsonl", "ack", "end", "start", "tmp"] {
            if let Some(p) = self.file(trial_id, ext) {
                let _ = std::fs::remove_file(p);
            }
        }
    }

    /// After a reconnect everything unacknowledged is sent again.
    pub fn rewind(&mut self) {
        for t in self.trials.values_mut() {
            t.sent_upto = t.acked;
            t.report_sent = false;
        }
    }

    /// The server could not store what it was sent of `trial_id`
    /// ([`crate::link::ServerMsg::Retry`]): its unacknowledged samples and
    /// its end report are sent again.
    pub fn rewind_trial(&mut self, trial_id: i64) {
        if let Some(t) = self.trials.get_mut(&trial_id) {
            t.sent_upto = t.acked;
            t.report_sent = false;
        }
    }

    /// Up to `max` unsent committed samples per trial, marking them sent.
    /// The samples are in seq order, so the first unsent one is found by
    /// bisection: a call costs O(log n + max) however many samples wait
    /// for their ack, and the onboard loop, which needs the same lock for
    /// every record, is never held up behind a long scan.
    pub fn next_batches(&mut self, max: usize) -> Vec<(i64, Vec<Sample>)> {
        let mut out = Vec::new();
        for (&id, t) in self.trials.iter_mut() {
            let committed = t.committed;
            let first = t.samples.partition_point(|s| t.sent_upto.is_some_and(|u| s.seq <= u));
            let batch: Vec<Sample> = t.samples[first..].iter().take_while(|s| s.seq < committed).take(max).cloned().collect();
            if let Some(last) = batch.last() {
                t.sent_upto = Some(last.seq);
                out.push((id, batch));
            }
        }
        out
    }

    /// End reports whose samples have all been sent, not yet sent themselves.
    pub fn reports_to_send(&mut self) -> Vec<TrialReport> {
        let mut out = Vec::new();
        for t in self.trials.values_mut() {
            let all_sent = t.next_seq == 0 || t.sent_upto.is_some_and(|u| u + 1 >= t.next_seq);
            if let (Some(r), false, true) = (&t.report, t.report_sent, all_sent) {
                out.push(r.clone());
                t.report_sent = true;
            }
        }
        out
    }
}

/// Writes a small file atomically and durably: temp file, fsync, rename.
fn write_synced(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
    }
    std::fs::rename(tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::TrialState;

    fn record(t: f64) -> TickRecord {
        let mut r: TickRecord = serde_json::from_value(serde_json::json!({
            "t": 0.0, "truth": {"x": 0.0, "y": 0.0, "theta": 0.0}, "truth_twist": {"v": 0.0, "omega": 0.0},
            "estimate": {"x": 0.0, "y": 0.0, "theta": 0.0},
            "reference": {"t": 0.0, "x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "omega": 0.0},
            "command": {"v": 0.0, "omega": 0.0}, "segment": "straight", "fix": 4, "control_step": false,
            "status": "ok", "solve_us": 0.0, "iterations": 0, "slip": 0.0
        }))
        .expect("a record");
        r.t = t;
        r
    }

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aros-spool-{tag}-{}-{:?}", std::process::id(), std::time::Instant::now()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn only_committed_samples_are_sent_and_survive_a_reopen() {
        let d = dir("commit");
        let mut s = Spool::open(Some(d.clone()), 100).unwrap();
        s.begin(7, "{}".into()).unwrap();
        for i in 0..5 {
            s.push(7, record(i as f64 * 0.04)).unwrap();
        }
        assert!(s.next_batches(100).is_empty(), "nothing is sent before it is on disk");
        s.commit().unwrap();
        assert_eq!(s.next_batches(100)[0].1.len(), 5);
        drop(s);
        let s = Spool::open(Some(d.clone()), 100).unwrap();
        assert_eq!(s.orphans(), vec![Orphan { trial_id: 7, samples: 5, start: Some("{}".into()) }]);
        let _ = std::fs::remove_dir_all(d);
    }

    #[test]
    fn a_torn_last_line_is_dropped_and_an_ack_beyond_the_spool_is_ignored() {
        let d = dir("torn");
        let mut s = Spool::open(Some(d.clone()), 100).unwrap();
        for i in 0..3 {
            s.push(1, record(i as f64)).unwrap();
        }
        s.commit().unwrap();
        drop(s);
        let mut f = std::fs::OpenOptions::new().append(true).open(d.join("trial-1.jsonl")).unwrap();
        f.write_all(b"{\"seq\":3,\"rec").unwrap();
        let mut s = Spool::open(Some(d.clone()), 100).unwrap();
        assert_eq!(s.total(1), 3);
        s.ack(1, 9_223_372_036_854_775_808).unwrap();
        assert_eq!(s.pending(), 3, "a forged ack past the spool drops nothing");
        s.ack(1, 1).unwrap();
        assert_eq!(s.pending(), 1);
        s.end(TrialReport { trial_id: 1, state: TrialState::Completed, total_samples: Some(3), reason: None, safety: None }).unwrap();
        s.ack(1, 2).unwrap();
        assert_eq!(s.held(), vec![1], "acks alone never drop a trial: its end must reach the server");
        s.finish(1);
        assert!(s.held().is_empty());
        assert!(std::fs::read_dir(&d).unwrap().next().is_none(), "a finished trial leaves no files");
        let _ = std::fs::remove_dir_all(d);
    }
}
