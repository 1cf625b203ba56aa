//! The telemetry spool: every sample of every trial until the server has
//! acknowledged it, in memory and, with a directory, on disk (one JSON-lines
//! file per trial plus its acknowledged seq), so a restarted agent resends
//! what was never stored. Bounded: beyond `capacity` unacknowledged samples
//! the agent refuses to start new trials rather than drop data.

use crate::link::{Sample, TrialReport};
use crate::trial::TickRecord;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Default)]
struct TrialSpool {
    samples: Vec<Sample>,
    next_seq: u64,
    acked: Option<u64>,
    sent_upto: Option<u64>,
    report: Option<TrialReport>,
    report_sent: bool,
}

#[derive(Debug, Default)]
pub struct Spool {
    dir: Option<PathBuf>,
    trials: BTreeMap<i64, TrialSpool>,
    pub capacity: usize,
}

impl Spool {
    /// Opens the spool, reloading unacknowledged samples from `dir`.
    pub fn open(dir: Option<PathBuf>, capacity: usize) -> std::io::Result<Self> {
        let mut s = Self { dir: dir.clone(), trials: BTreeMap::new(), capacity };
        if let Some(d) = &dir {
            std::fs::create_dir_all(d)?;
            for e in std::fs::read_dir(d)? {
                let p = e?.path();
                let Some(id) = p
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.strip_prefix("trial-"))
                    .and_then(|n| n.strip_suffix(".jsonl"))
                    .and_then(|n| n.parse::<i64>().ok())
                else {
                    continue;
                };
                let acked = std::fs::read_to_string(d.join(format!("trial-{id}.ack"))).ok().and_then(|t| t.trim().parse::<u64>().ok());
                let report = std::fs::read_to_string(d.join(format!("trial-{id}.end"))).ok().and_then(|t| serde_json::from_str(&t).ok());
                let text = std::fs::read_to_string(&p)?;
                let mut t = TrialSpool { acked, sent_upto: acked, report, ..Default::default() };
                for line in text.lines() {
                    if let Ok(sm) = serde_json::from_str::<Sample>(line) {
                        t.next_seq = t.next_seq.max(sm.seq + 1);
                        if acked.is_none_or(|a| sm.seq > a) {
                            t.samples.push(sm);
                        }
                    }
                }
                s.trials.insert(id, t);
            }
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

    /// Appends a record of `trial_id`; returns its seq.
    pub fn push(&mut self, trial_id: i64, record: TickRecord) -> std::io::Result<u64> {
        let path = self.file(trial_id, "jsonl");
        let t = self.trials.entry(trial_id).or_default();
        let s = Sample { seq: t.next_seq, record };
        t.next_seq += 1;
        if let Some(p) = path {
            let mut f = std::fs::OpenOptions::new().create(true).append(true).open(p)?;
            writeln!(f, "{}", serde_json::to_string(&s).unwrap_or_default())?;
        }
        let seq = s.seq;
        t.samples.push(s);
        Ok(seq)
    }

    /// Records the end of a trial; it is resent until the server acknowledges every sample.
    pub fn end(&mut self, report: TrialReport) -> std::io::Result<()> {
        if let Some(p) = self.file(report.trial_id, "end") {
            std::fs::write(p, serde_json::to_string(&report).unwrap_or_default())?;
        }
        let t = self.trials.entry(report.trial_id).or_default();
        t.report = Some(report);
        t.report_sent = false;
        Ok(())
    }

    pub fn total(&self, trial_id: i64) -> u64 {
        self.trials.get(&trial_id).map(|t| t.next_seq).unwrap_or(0)
    }

    /// The server stored everything up to `upto`.
    pub fn ack(&mut self, trial_id: i64, upto: u64) -> std::io::Result<()> {
        let ack_file = self.file(trial_id, "ack");
        let Some(t) = self.trials.get_mut(&trial_id) else {
            return Ok(());
        };
        if t.acked.is_some_and(|a| a >= upto) {
            return Ok(());
        }
        t.acked = Some(upto);
        t.samples.retain(|s| s.seq > upto);
        if let Some(p) = ack_file {
            std::fs::write(p, upto.to_string())?;
        }
        let finished = t.report.is_some() && t.samples.is_empty() && t.next_seq.checked_sub(1).is_none_or(|last| upto >= last);
        if finished {
            self.trials.remove(&trial_id);
            for ext in ["jsonl", "ack", "end"] {
                if let Some(p) = self.file(trial_id, ext) {
                    let _ = std::fs::remove_file(p);
                }
            }
        }
        Ok(())
    }

    /// After a reconnect everything unacknowledged is sent again.
    pub fn rewind(&mut self) {
        for t in self.trials.values_mut() {
            t.sent_upto = t.acked;
            t.report_sent = false;
        }
    }

    /// Up to `max` unsent samples per trial, marking them sent.
    pub fn next_batches(&mut self, max: usize) -> Vec<(i64, Vec<Sample>)> {
        let mut out = Vec::new();
        for (&id, t) in self.trials.iter_mut() {
            let batch: Vec<Sample> = t.samples.iter().filter(|s| t.sent_upto.is_none_or(|u| s.seq > u)).take(max).cloned().collect();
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
