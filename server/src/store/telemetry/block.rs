//! The compact, lossless encoding of a run of consecutive telemetry
//! samples: one block per up to [`BLOCK_SAMPLES`] samples of a sealed trial.
//!
//! **Layout (version 1).** The samples are laid out by column. Each `f64`
//! column is stored as the XOR of every value's bits with a prediction
//! (the previous value; for the clock `t`, the linear extrapolation of the
//! two before; for the reference's `t`, the sample's own `t`), so that a
//! slowly varying or repeating signal leaves its high bytes zero. The XORs
//! are split into eight byte planes, and the whole block is deflated: zero
//! planes and repeats cost next to nothing, while noisy mantissas stay as
//! they are. Nothing is rounded: decoding gives back every bit.
//!
//! The small fields (segment, status) are indices into a per-block
//! dictionary of their serde names, so a new enum variant needs no format
//! change; the options and flags are one byte per sample.
//!
//! A sample's raw inputs (the messages its tick consumed and sent), when it
//! has them, follow the columns: for each such sample (flagged
//! [`HAS_INPUTS`]) their length, LEB128, then their JSON, deflated with the
//! rest. A block without inputs is laid out as before.
//!
//! Measured on simulated 25 Hz trials of the orchard path (`tests` below):
//! 67–72 bytes per sample, against 583–596 of JSON for the same records.

use aros_agent::control::ControlStatus;
use aros_agent::geometry::{Pose, Twist};
use aros_agent::orchard::Segment;
use aros_agent::record::TickRecord;
use aros_agent::reference::ReferenceSample;
use flate2::read::DeflateDecoder;
use flate2::write::DeflateEncoder;
use std::io::{Read, Write};

/// Samples per block at most.
pub const BLOCK_SAMPLES: usize = 1000;

const VERSION: u8 = 1;

/// Why a stored block (or row, [`super::row`]) cannot be decoded.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BlockError {
    #[error("the block is not deflate data: {0}")]
    Inflate(String),
    #[error("the block has format version {0}; this server reads version {VERSION}")]
    Version(u8),
    #[error("the block ends early, in {0}")]
    Truncated(&'static str),
    #[error("the block names an unknown {field}: `{value}`")]
    Unknown { field: &'static str, value: String },
    #[error("the block holds {0} samples; at most {BLOCK_SAMPLES} fit")]
    TooMany(usize),
    #[error("the row is JSON that is not a record: {0}")]
    Json(String),
    #[error("the row has {0} bytes past its end")]
    Trailing(usize),
}

/// The presence flags of one sample (a block's and a row's, [`super::row`]).
pub(super) const HAS_TRUTH: u8 = 1;
pub(super) const HAS_TWIST: u8 = 2;
pub(super) const HAS_SLIP: u8 = 4;
pub(super) const CONTROL_STEP: u8 = 8;
pub(super) const REINITIALISED: u8 = 16;
/// The sample has raw inputs ([`aros_agent::raw_input`], as JSON).
pub(super) const HAS_INPUTS: u8 = 64;

/// How a column's values are predicted before the XOR.
#[derive(Clone, Copy)]
enum Predict {
    Previous,
    Linear,
    /// The same sample's value in column 0 (`t`).
    Clock,
}

/// How many f64 columns a sample has.
const COLUMNS: usize = 19;

/// A sample's f64 columns, in stored order (absent options as 0, with
/// their presence in the flags).
fn columns(r: &TickRecord) -> [f64; COLUMNS] {
    let p = r.truth.unwrap_or_default();
    let w = r.truth_twist.unwrap_or_default();
    let f = &r.reference;
    [
        r.t,
        f.t,
        p.x,
        p.y,
        p.theta,
        w.v,
        w.omega,
        r.estimate.x,
        r.estimate.y,
        r.estimate.theta,
        f.x,
        f.y,
        f.theta,
        f.v,
        f.omega,
        r.command.v,
        r.command.omega,
        r.solve_us,
        r.slip.unwrap_or(0.0),
    ]
}

fn predictor(column: usize) -> Predict {
    match column {
        0 => Predict::Linear,
        1 => Predict::Clock,
        _ => Predict::Previous,
    }
}

pub use aros_agent::record::name_of;

pub(super) fn from_name<T: serde::de::DeserializeOwned>(field: &'static str, name: &str) -> Result<T, BlockError> {
    serde_json::from_value(serde_json::Value::String(name.to_string())).map_err(|_| BlockError::Unknown { field, value: name.to_string() })
}

/// Index of `name` in `dict`, added when new.
fn intern(dict: &mut Vec<String>, name: String) -> u8 {
    match dict.iter().position(|d| *d == name) {
        Some(i) => i as u8,
        None => {
            dict.push(name);
            (dict.len() - 1) as u8
        }
    }
}

/// A sample's presence flags and booleans.
pub(super) fn flags_of(r: &TickRecord) -> u8 {
    [
        (r.truth.is_some(), HAS_TRUTH),
        (r.truth_twist.is_some(), HAS_TWIST),
        (r.slip.is_some(), HAS_SLIP),
        (r.control_step, CONTROL_STEP),
        (r.reinitialised, REINITIALISED),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .fold(0, |flags, (_, bit)| flags | bit)
}

/// A name as [`Reader::name`] reads it: its length in a byte, then its UTF-8.
pub(super) fn put_name(out: &mut Vec<u8>, name: &str) {
    out.push(name.len() as u8);
    out.extend_from_slice(name.as_bytes());
}

pub(super) fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Encodes consecutive samples (at most [`BLOCK_SAMPLES`]).
pub fn encode(records: &[TickRecord]) -> Vec<u8> {
    encode_with(records, &[])
}

/// Encodes consecutive samples with their raw inputs' JSON (`inputs[i]`
/// is sample i's; missing entries are none).
pub fn encode_with(records: &[TickRecord], inputs: &[Option<&[u8]>]) -> Vec<u8> {
    assert!(records.len() <= BLOCK_SAMPLES, "a block holds at most {BLOCK_SAMPLES} samples");
    let input = |i: usize| inputs.get(i).copied().flatten();
    let n = records.len();
    let mut raw = Vec::with_capacity(n * (COLUMNS * 8 + 8) + 64);
    raw.push(VERSION);
    put_varint(&mut raw, n as u64);
    // Dictionaries and the small columns.
    let (mut segments, mut statuses) = (Vec::new(), Vec::new());
    let seg: Vec<u8> = records.iter().map(|r| intern(&mut segments, name_of(&r.segment))).collect();
    let sta: Vec<u8> = records.iter().map(|r| intern(&mut statuses, name_of(&r.status))).collect();
    for dict in [&segments, &statuses] {
        raw.push(dict.len() as u8);
        for name in dict {
            put_name(&mut raw, name);
        }
    }
    raw.extend_from_slice(&seg);
    raw.extend_from_slice(&sta);
    raw.extend(records.iter().map(|r| r.fix));
    raw.extend(records.iter().enumerate().map(|(i, r)| flags_of(r) | if input(i).is_some() { HAS_INPUTS } else { 0 }));
    for r in records {
        put_varint(&mut raw, u64::from(r.iterations));
    }
    // The f64 columns: XOR with the prediction, as byte planes.
    let values: Vec<[f64; COLUMNS]> = records.iter().map(columns).collect();
    let mut xors = vec![0u64; n];
    for c in 0..COLUMNS {
        for i in 0..n {
            xors[i] = values[i][c].to_bits() ^ predict(predictor(c), &values, i, c).to_bits();
        }
        for plane in 0..8 {
            raw.extend(xors.iter().map(|x| (x >> (8 * plane)) as u8));
        }
    }
    for bytes in (0..n).filter_map(input) {
        put_varint(&mut raw, bytes.len() as u64);
        raw.extend_from_slice(bytes);
    }
    let mut z = DeflateEncoder::new(Vec::with_capacity(raw.len() / 3), flate2::Compression::default());
    z.write_all(&raw).expect("deflate into memory");
    z.finish().expect("deflate into memory")
}

/// The prediction of `values[i][c]` from what the decoder already has.
fn predict(p: Predict, values: &[[f64; COLUMNS]], i: usize, c: usize) -> f64 {
    match p {
        Predict::Previous if i >= 1 => values[i - 1][c],
        Predict::Linear if i >= 2 => 2.0 * values[i - 1][c] - values[i - 2][c],
        Predict::Linear if i == 1 => values[0][c],
        Predict::Clock => values[i][0],
        _ => 0.0,
    }
}

/// A cursor over the inflated bytes (or a row's).
pub(super) struct Reader<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) at: usize,
}

impl<'a> Reader<'a> {
    pub(super) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], BlockError> {
        let s = self.bytes.get(self.at..self.at + n).ok_or(BlockError::Truncated(what))?;
        self.at += n;
        Ok(s)
    }

    pub(super) fn byte(&mut self, what: &'static str) -> Result<u8, BlockError> {
        Ok(self.take(1, what)?[0])
    }

    pub(super) fn varint(&mut self, what: &'static str) -> Result<u64, BlockError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = self.byte(what)?;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(BlockError::Truncated(what))
    }

    fn dict(&mut self, what: &'static str) -> Result<Vec<String>, BlockError> {
        let k = self.byte(what)?;
        (0..k).map(|_| self.name(what)).collect()
    }

    /// A name: its length in a byte, then its UTF-8.
    pub(super) fn name(&mut self, what: &'static str) -> Result<String, BlockError> {
        let len = self.byte(what)? as usize;
        Ok(String::from_utf8_lossy(self.take(len, what)?).into_owned())
    }

    pub(super) fn f64(&mut self, what: &'static str) -> Result<f64, BlockError> {
        let b = self.take(8, what)?;
        Ok(f64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
}

/// Entry `i` of a block's dictionary.
fn pick<T: Copy>(dict: &[T], i: u8, field: &'static str) -> Result<T, BlockError> {
    dict.get(i as usize).copied().ok_or(BlockError::Unknown { field, value: i.to_string() })
}

/// Decodes a block back into its samples, bit for bit.
pub fn decode(block: &[u8]) -> Result<Vec<TickRecord>, BlockError> {
    decode_with(block).map(|(records, _)| records)
}

/// Each sample's raw inputs' JSON, if it has any.
pub type InputsJson = Vec<Option<Vec<u8>>>;

/// A block's samples and each one's raw inputs' JSON, if it has any.
pub fn decode_with(block: &[u8]) -> Result<(Vec<TickRecord>, InputsJson), BlockError> {
    let mut raw = Vec::new();
    DeflateDecoder::new(block).read_to_end(&mut raw).map_err(|e| BlockError::Inflate(e.to_string()))?;
    let mut r = Reader { bytes: &raw, at: 0 };
    let version = r.byte("the version")?;
    if version != VERSION {
        return Err(BlockError::Version(version));
    }
    let n = r.varint("the sample count")? as usize;
    if n > BLOCK_SAMPLES {
        return Err(BlockError::TooMany(n));
    }
    let segments: Vec<Segment> = r.dict("the segment names")?.iter().map(|s| from_name("segment", s)).collect::<Result<_, _>>()?;
    let statuses: Vec<ControlStatus> = r.dict("the status names")?.iter().map(|s| from_name("status", s)).collect::<Result<_, _>>()?;
    let seg = r.take(n, "the segments")?;
    let sta = r.take(n, "the statuses")?;
    let fix = r.take(n, "the fixes")?;
    let flags = r.take(n, "the flags")?;
    let iterations: Vec<u32> = (0..n).map(|_| r.varint("the iterations").map(|v| v as u32)).collect::<Result<_, _>>()?;
    let mut values = vec![[0.0f64; COLUMNS]; n];
    for c in 0..COLUMNS {
        let planes = r.take(8 * n, "the values")?;
        for i in 0..n {
            let x = (0..8).fold(0u64, |x, p| x | u64::from(planes[p * n + i]) << (8 * p));
            values[i][c] = f64::from_bits(x ^ predict(predictor(c), &values, i, c).to_bits());
        }
    }
    let inputs = (0..n)
        .map(|i| {
            if flags[i] & HAS_INPUTS == 0 {
                return Ok(None);
            }
            let len = usize::try_from(r.varint("the inputs")?).map_err(|_| BlockError::Truncated("the inputs"))?;
            Ok(Some(r.take(len, "the inputs")?.to_vec()))
        })
        .collect::<Result<Vec<_>, BlockError>>()?;
    let records = (0..n)
        .map(|i| {
            let v = &values[i];
            let f = flags[i];
            Ok(TickRecord {
                t: v[0],
                truth: (f & HAS_TRUTH != 0).then(|| Pose::new(v[2], v[3], v[4])),
                truth_twist: (f & HAS_TWIST != 0).then(|| Twist::new(v[5], v[6])),
                estimate: Pose::new(v[7], v[8], v[9]),
                reference: ReferenceSample { t: v[1], x: v[10], y: v[11], theta: v[12], v: v[13], omega: v[14] },
                command: Twist::new(v[15], v[16]),
                segment: pick(&segments, seg[i], "segment")?,
                fix: fix[i],
                control_step: f & CONTROL_STEP != 0,
                status: pick(&statuses, sta[i], "status")?,
                solve_us: v[17],
                iterations: iterations[i],
                slip: (f & HAS_SLIP != 0).then_some(v[18]),
                reinitialised: f & REINITIALISED != 0,
            })
        })
        .collect::<Result<Vec<_>, BlockError>>()?;
    Ok((records, inputs))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use aros_agent::control::ControllerParams;
    use aros_agent::trial::{run_trial, TrialConfig};
    use proptest::prelude::*;

    /// The first `seconds` of a simulated trial of the orchard path.
    fn simulated(controller: &str, seconds: f64) -> Vec<TickRecord> {
        let cfg = TrialConfig { controller: ControllerParams::default_for(controller.parse().unwrap()), ..TrialConfig::default() };
        let mut records = run_trial(&cfg, &mut |_| {}).unwrap().records;
        records.retain(|r| r.t < seconds);
        records
    }

    /// Every bit comes back, and a simulated trial takes well under 100
    /// bytes a sample (the JSON rows took about 445).
    #[test]
    fn simulated_trials_round_trip_bit_for_bit_in_under_100_bytes_a_sample() {
        for controller in ["pd", "nmpc"] {
            let records = simulated(controller, 120.0);
            let mut bytes = 0;
            for chunk in records.chunks(BLOCK_SAMPLES) {
                let block = encode(chunk);
                bytes += block.len();
                let back = decode(&block).unwrap();
                assert_eq!(back.len(), chunk.len());
                for (a, b) in chunk.iter().zip(&back) {
                    assert_eq!(serde_json::to_string(a).unwrap(), serde_json::to_string(b).unwrap());
                }
            }
            let per = bytes as f64 / records.len() as f64;
            let json = records.iter().map(|r| serde_json::to_string(r).unwrap().len()).sum::<usize>() as f64 / records.len() as f64;
            eprintln!("{controller}: {per:.1} bytes a sample in blocks, {json:.1} as JSON");
            assert!(per < 100.0, "{controller}: {per:.1} bytes a sample");
        }
    }

    /// A simulated robot's raw inputs (odometry, IMU, GGA and commands, as
    /// the onboard agent records them) come back byte for byte, and cost a
    /// fraction of their JSON once deflated with the block.
    #[test]
    fn raw_inputs_round_trip_and_compact() {
        let cfg = TrialConfig::default();
        let path = std::sync::Arc::new(aros_agent::orchard::Path::orchard(&cfg.orchard, &cfg.path));
        let mut runner = aros_agent::trial::TrialRunner::new(cfg, path).unwrap();
        runner.record_inputs();
        runner.advance_to(60.0);
        let records = runner.records().to_vec();
        let mut inputs: Vec<Option<Vec<u8>>> = vec![None; records.len()];
        for (i, list) in runner.take_inputs() {
            inputs[i] = Some(serde_json::to_vec(&list).unwrap());
        }
        assert!(inputs.iter().filter(|i| i.is_some()).count() > records.len() * 9 / 10, "every tick sends a command");
        let (mut bytes, mut json) = (0, 0);
        for (chunk, ins) in records.chunks(BLOCK_SAMPLES).zip(inputs.chunks(BLOCK_SAMPLES)) {
            let refs: Vec<Option<&[u8]>> = ins.iter().map(|i| i.as_deref()).collect();
            let block = encode_with(chunk, &refs);
            bytes += block.len();
            json += ins.iter().flatten().map(Vec::len).sum::<usize>();
            let (back, back_inputs) = decode_with(&block).unwrap();
            assert_eq!(back_inputs, ins);
            assert!(chunk.iter().zip(&back).all(|(a, b)| same_bits(a, b)));
            assert_eq!(decode(&block).unwrap().len(), chunk.len());
        }
        eprintln!("with raw inputs: {:.1} bytes a sample in blocks, their JSON {:.1}", bytes as f64 / records.len() as f64, json as f64 / records.len() as f64);
        assert!(bytes * 5 < json, "blocks {bytes} bytes, the inputs' JSON {json}");
    }

    /// Damaged or foreign blocks are refused with the reason, never a panic.
    #[test]
    fn damaged_blocks_are_refused_by_name() {
        assert!(matches!(decode(b"not deflate"), Err(BlockError::Inflate(_))));
        let good = encode(&simulated("pd", 4.0));
        let mut raw = Vec::new();
        DeflateDecoder::new(&good[..]).read_to_end(&mut raw).unwrap();
        let deflate = |raw: &[u8]| {
            let mut z = DeflateEncoder::new(Vec::new(), flate2::Compression::fast());
            z.write_all(raw).unwrap();
            z.finish().unwrap()
        };
        assert_eq!(decode(&deflate(&raw[..raw.len() - 3])), Err(BlockError::Truncated("the values")));
        let mut v2 = raw.clone();
        v2[0] = 2;
        assert_eq!(decode(&deflate(&v2)), Err(BlockError::Version(2)));
        for cut in 0..raw.len().min(300) {
            let _ = decode(&deflate(&raw[..cut]));
        }
    }

    fn arb_f64() -> impl Strategy<Value = f64> {
        prop_oneof![any::<f64>(), -1e4..1e4f64, Just(0.0), Just(-0.0), Just(f64::NAN)]
    }

    /// Any sample at all: NaNs, infinities, each option present or not, the
    /// reference's clock the sample's or its own.
    pub(in crate::store::telemetry) fn arb_record() -> impl Strategy<Value = TickRecord> {
        (proptest::collection::vec(arb_f64(), COLUMNS), any::<u8>(), any::<u32>(), 0..3u8, any::<bool>()).prop_map(|(v, flags, its, seg, own_clock)| {
            let mut r = TickRecord {
                t: v[0],
                truth: (flags & 1 != 0).then(|| Pose::new(v[2], v[3], v[4])),
                truth_twist: (flags & 2 != 0).then(|| Twist::new(v[5], v[6])),
                estimate: Pose::new(v[7], v[8], v[9]),
                reference: ReferenceSample { t: v[1], x: v[10], y: v[11], theta: v[12], v: v[13], omega: v[14] },
                command: Twist::new(v[15], v[16]),
                segment: [Segment::Straight, Segment::SmallTTurn, Segment::LargeTTurn][seg as usize],
                fix: flags,
                control_step: flags & 8 != 0,
                status: if flags & 32 != 0 { ControlStatus::SafeStop } else { ControlStatus::Ok },
                solve_us: v[17],
                iterations: its,
                slip: (flags & 4 != 0).then_some(v[18]),
                reinitialised: flags & 16 != 0,
            };
            // Most records' reference is sampled at their own `t`.
            if !own_clock {
                r.reference.t = r.t;
            }
            r
        })
    }

    /// Both records, field by field, bit for bit.
    pub(in crate::store::telemetry) fn same_bits(a: &TickRecord, b: &TickRecord) -> bool {
        columns(a).map(f64::to_bits) == columns(b).map(f64::to_bits)
            && (a.truth.is_some(), a.truth_twist.is_some(), a.slip.is_some()) == (b.truth.is_some(), b.truth_twist.is_some(), b.slip.is_some())
            && (a.segment, a.status, a.fix, a.control_step, a.iterations, a.reinitialised)
                == (b.segment, b.status, b.fix, b.control_step, b.iterations, b.reinitialised)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
        /// Any samples at all, NaNs and infinities included, come back with
        /// the same bits.
        #[test]
        fn any_samples_round_trip(records in proptest::collection::vec(arb_record(), 0..60)) {
            let back = decode(&encode(&records)).unwrap();
            prop_assert_eq!(back.len(), records.len());
            for (a, b) in records.iter().zip(&back) {
                prop_assert!(same_bits(a, b), "{a:?} came back as {b:?}");
            }
        }
    }
}
