//! One running sample as it is stored: a row's bytes.
//!
//! Until a trial is sealed and compacted into blocks ([`super::block`]), its
//! samples are rows, one per sample, written by the link's writer as they
//! come. They were the agent's JSON text (about 300 bytes for a robot's
//! record, 590 for a simulated one with ground truth); on SQLite every byte
//! is written to the WAL in whole pages, then checkpointed, so at 1000
//! agents at 25 Hz the row size set how many pages each commit wrote and
//! the ack latency with it (in the ingest benchmark, docs/ingest.md, a
//! build that padded each row raised the rt 1000 ack p99 by about half,
//! and binary rows took the 100-agent flood 29 % higher). So rows are this fixed binary
//! layout instead, 112 bytes for a robot's record and 160 for a simulated
//! one, lossless (every `f64` bit by bit):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | format version, 1 (a JSON row starts with `{`) |
//! | 1 | flags: truth, twist and slip present, control step, re-initialised ([`super::block`]'s bits), and [`OWN_CLOCK`] |
//! | 1 | GGA fix quality |
//! | 1–5 | solver iterations, LEB128 |
//! | 1 + n, 1 + n | segment and status: serde name, length-prefixed |
//! | 8 each | `t`; the reference's `t` if [`OWN_CLOCK`]; truth x, y, θ if present; twist v, ω if present; estimate x, y, θ; reference x, y, θ, v, ω; command v, ω; solve µs; slip if present (little-endian IEEE 754) |
//! | 1–5 + n | the tick's raw inputs if [`HAS_INPUTS`]: their length, LEB128, then their JSON ([`aros_agent::raw_input`]) |
//!
//! Nothing changes on the wire (the agent still sends JSON, and the
//! session already parses it to check it). [`decode`] reads the JSON rows
//! stored before this layout too, so a database upgraded while a trial
//! runs keeps every sample. PostgreSQL's column became `BYTEA` (migration
//! `postgres/0004_binary_rows.sql`, the JSON rows kept as their bytes);
//! SQLite's keeps its declared `TEXT`, since SQLite stores a BLOB as a BLOB
//! whatever a column's affinity ([`super::rows::read`] reads both as bytes).

use super::block::{
    flags_of, from_name, name_of, put_name, put_varint, BlockError, Reader, CONTROL_STEP, HAS_INPUTS, HAS_SLIP, HAS_TRUTH, HAS_TWIST, REINITIALISED,
};
use aros_agent::geometry::{Pose, Twist};
use aros_agent::record::TickRecord;
use aros_agent::reference::ReferenceSample;

const VERSION: u8 = 1;
/// Flag: the reference's clock is not the sample's (and is stored).
pub const OWN_CLOCK: u8 = 32;

/// A record's row.
pub fn encode(r: &TickRecord) -> Vec<u8> {
    encode_with(r, None)
}

/// A record's row with its tick's raw inputs (their JSON), if any.
pub fn encode_with(r: &TickRecord, inputs: Option<&[u8]>) -> Vec<u8> {
    let mut out = Vec::with_capacity(176 + inputs.map_or(0, <[u8]>::len));
    let own_clock = r.reference.t.to_bits() != r.t.to_bits();
    let flags = flags_of(r) | if own_clock { OWN_CLOCK } else { 0 } | if inputs.is_some() { HAS_INPUTS } else { 0 };
    out.extend([VERSION, flags, r.fix]);
    put_varint(&mut out, u64::from(r.iterations));
    for name in [name_of(&r.segment), name_of(&r.status)] {
        put_name(&mut out, &name);
    }
    let f = &r.reference;
    let mut put = |v: f64| out.extend_from_slice(&v.to_le_bytes());
    put(r.t);
    if own_clock {
        put(f.t);
    }
    if let Some(p) = r.truth {
        [p.x, p.y, p.theta].into_iter().for_each(&mut put);
    }
    if let Some(w) = r.truth_twist {
        [w.v, w.omega].into_iter().for_each(&mut put);
    }
    [r.estimate.x, r.estimate.y, r.estimate.theta, f.x, f.y, f.theta, f.v, f.omega, r.command.v, r.command.omega, r.solve_us].into_iter().for_each(&mut put);
    if let Some(s) = r.slip {
        put(s);
    }
    if let Some(i) = inputs {
        put_varint(&mut out, i.len() as u64);
        out.extend_from_slice(i);
    }
    out
}

/// A row back into its record: this layout, or the JSON of older rows.
pub fn decode(row: &[u8]) -> Result<TickRecord, BlockError> {
    split(row).map(|(r, _)| r)
}

/// A row back into its record and its raw inputs' JSON, if it has any.
pub fn split(row: &[u8]) -> Result<(TickRecord, Option<&[u8]>), BlockError> {
    match row.first() {
        Some(&VERSION) => {}
        Some(b'{') => return serde_json::from_slice(row).map(|r| (r, None)).map_err(|e| BlockError::Json(e.to_string())),
        Some(&v) => return Err(BlockError::Version(v)),
        None => return Err(BlockError::Truncated("the version")),
    }
    let mut r = Reader { bytes: row, at: 1 };
    let flags = r.byte("the flags")?;
    let fix = r.byte("the fix")?;
    let iterations = u32::try_from(r.varint("the iterations")?).map_err(|_| BlockError::Unknown { field: "iterations", value: "over u32".into() })?;
    let segment = from_name("segment", &r.name("the segment")?)?;
    let status = from_name("status", &r.name("the status")?)?;
    let t = r.f64("the values")?;
    let ref_t = if flags & OWN_CLOCK != 0 { r.f64("the values")? } else { t };
    let truth = if flags & HAS_TRUTH != 0 { Some(Pose::new(r.f64("the truth")?, r.f64("the truth")?, r.f64("the truth")?)) } else { None };
    let truth_twist = if flags & HAS_TWIST != 0 { Some(Twist::new(r.f64("the twist")?, r.f64("the twist")?)) } else { None };
    let mut v = [0.0; 11];
    for x in &mut v {
        *x = r.f64("the values")?;
    }
    let slip = if flags & HAS_SLIP != 0 { Some(r.f64("the slip")?) } else { None };
    let inputs = if flags & HAS_INPUTS != 0 {
        let n = usize::try_from(r.varint("the inputs")?).map_err(|_| BlockError::Truncated("the inputs"))?;
        Some(r.take(n, "the inputs")?)
    } else {
        None
    };
    if r.at != row.len() {
        return Err(BlockError::Trailing(row.len() - r.at));
    }
    let record = TickRecord {
        t,
        truth,
        truth_twist,
        estimate: Pose::new(v[0], v[1], v[2]),
        reference: ReferenceSample { t: ref_t, x: v[3], y: v[4], theta: v[5], v: v[6], omega: v[7] },
        command: Twist::new(v[8], v[9]),
        segment,
        fix,
        control_step: flags & CONTROL_STEP != 0,
        status,
        solve_us: v[10],
        iterations,
        slip,
        reinitialised: flags & REINITIALISED != 0,
    };
    Ok((record, inputs))
}

#[cfg(test)]
mod tests {
    use super::super::block::tests::{arb_record, same_bits};
    use super::*;
    use proptest::prelude::*;

    /// A robot's record (no ground truth) as the benchmark and a field
    /// agent send it, and a simulated one: the sizes the module doc quotes.
    #[test]
    fn a_robots_row_is_112_bytes_and_a_simulated_one_160() {
        let cfg = aros_agent::trial::TrialConfig::default();
        let sim = aros_agent::trial::run_trial(&cfg, &mut |_| {}).unwrap().records.swap_remove(100);
        assert!(sim.truth.is_some() && sim.slip.is_some());
        let robot = TickRecord { truth: None, truth_twist: None, slip: None, ..sim };
        let (a, b) = (encode(&robot), encode(&sim));
        assert_eq!((a.len(), b.len()), (112, 160), "segment {:?}, status {:?}", robot.segment, robot.status);
        let json = serde_json::to_string(&sim).unwrap().len();
        assert!(json > 3 * b.len(), "JSON {json} bytes");
        assert!(same_bits(&decode(&b).unwrap(), &sim) && same_bits(&decode(&a).unwrap(), &robot));
    }

    /// A row keeps its tick's raw inputs, byte for byte, and its record reads as before.
    #[test]
    fn raw_inputs_ride_in_the_row() {
        let sim = aros_agent::trial::run_trial(&aros_agent::trial::TrialConfig::default(), &mut |_| {}).unwrap().records.swap_remove(9);
        let inputs = br#"[{"t":0.36,"arrived":0.36,"topic":"cmd_vel","msg":{"linear":{"x":0.5,"y":0,"z":0},"angular":{"x":0,"y":0,"z":0.1}}}]"#;
        let row = encode_with(&sim, Some(inputs));
        let (back, got) = split(&row).unwrap();
        assert!(same_bits(&back, &sim));
        assert_eq!(got, Some(&inputs[..]));
        assert!(same_bits(&decode(&row).unwrap(), &sim));
        assert_eq!(split(&encode(&sim)).unwrap().1, None);
        for cut in 1..row.len() {
            assert!(split(&row[..cut]).is_err(), "cut at {cut}");
        }
    }

    /// Rows stored as JSON before this layout still read.
    #[test]
    fn json_rows_still_read() {
        let sim = aros_agent::trial::run_trial(&aros_agent::trial::TrialConfig::default(), &mut |_| {}).unwrap().records.swap_remove(7);
        let json = serde_json::to_vec(&sim).unwrap();
        assert!(same_bits(&decode(&json).unwrap(), &sim));
    }

    /// A damaged row is refused with what is wrong, never a panic.
    #[test]
    fn damaged_rows_are_refused_by_name() {
        let row = encode(&aros_agent::trial::run_trial(&aros_agent::trial::TrialConfig::default(), &mut |_| {}).unwrap().records.swap_remove(3));
        assert_eq!(decode(&[]), Err(BlockError::Truncated("the version")));
        assert_eq!(decode(&[9]), Err(BlockError::Version(9)));
        assert!(matches!(decode(b"{\"t\": 1"), Err(BlockError::Json(_))));
        assert_eq!(decode(&[row.as_slice(), &[0]].concat()), Err(BlockError::Trailing(1)));
        for cut in 1..row.len() {
            assert!(matches!(decode(&row[..cut]), Err(BlockError::Truncated(_))), "cut at {cut}");
        }
        let mut bad = row.clone();
        bad[4] = 3; // the segment's name, shortened to a prefix
        assert!(decode(&bad).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
        /// Any record at all comes back bit for bit.
        #[test]
        fn any_record_round_trips(r in arb_record()) {
            let back = decode(&encode(&r)).unwrap();
            prop_assert!(same_bits(&r, &back), "{r:?} came back as {back:?}");
        }

        /// Any bytes at all are a record or a named error.
        #[test]
        fn any_bytes_decode_or_err(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode(&bytes);
        }
    }
}
