//! The telemetry record: one per 25 Hz motor tick, written by the onboard
//! loop, spooled, sent over the link, stored by the server, and read back by
//! the metrics and every export. A leaf: it imports only plain data types.

use crate::control::ControlStatus;
use crate::geometry::{Pose, Twist};
use crate::orchard::Segment;
use crate::reference::ReferenceSample;
use serde::{Deserialize, Serialize};

/// One 25 Hz record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    pub t: f64,
    /// The simulator's ground truth (pose, twist, slip): present in
    /// simulated worlds only, absent (not zero) in a real robot's records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Pose>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_twist: Option<Twist>,
    pub estimate: Pose,
    pub reference: ReferenceSample,
    pub command: Twist,
    pub segment: Segment,
    /// GGA fix quality of the latest sentence.
    pub fix: u8,
    /// True on the ticks where the controller ran.
    pub control_step: bool,
    pub status: ControlStatus,
    pub solve_us: f64,
    pub iterations: u32,
    /// Mean absolute wheel slip (simulated worlds only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip: Option<f64>,
    /// True when this tick's control step re-initialised a tube's nominal
    /// state (TBNMPC, MPSMC); absent in records of older agents.
    #[serde(default)]
    pub reinitialised: bool,
}

/// One value of a record's column.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    /// A number in the column's unit.
    Num(f64),
    /// A count or a code (the fix quality, SQP iterations).
    Int(u64),
    Flag(bool),
    /// An enum's serde name (`straight`, `converged`).
    Name(String),
    /// Not in this record (ground truth of a real robot's record).
    Absent,
}

impl Cell {
    /// The cell as CSV text: numbers to `digits` decimals, flags as 0/1,
    /// absent as empty.
    pub fn csv(&self, digits: usize) -> String {
        match self {
            Cell::Num(v) if v.is_finite() => format!("{v:.digits$}"),
            Cell::Num(_) | Cell::Absent => String::new(),
            Cell::Int(n) => n.to_string(),
            Cell::Flag(b) => u8::from(*b).to_string(),
            Cell::Name(s) => s.clone(),
        }
    }

    /// The cell as JSON: numbers as numbers (not finite: null), absent as null.
    pub fn json(&self) -> serde_json::Value {
        match self {
            Cell::Num(v) => serde_json::Number::from_f64(*v).map_or(serde_json::Value::Null, serde_json::Value::Number),
            Cell::Int(n) => (*n).into(),
            Cell::Flag(b) => (*b).into(),
            Cell::Name(s) => s.clone().into(),
            Cell::Absent => serde_json::Value::Null,
        }
    }
}

/// One column of the telemetry record: every export, the CSV of the
/// server and of the CLI, the MCAP's `/aros/record` channel, is written
/// by looping over [`COLUMNS`], so a field is declared once, here.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    /// The column's name in CSV headers and flat JSON (`x_est`).
    pub name: &'static str,
    /// Where the value sits in the record's serde form (`estimate.x`).
    pub path: &'static str,
    /// SI unit, or "" for codes, flags and names.
    pub unit: &'static str,
    /// Decimals in CSV.
    pub digits: usize,
    pub get: fn(&TickRecord) -> Cell,
}

/// The serde name of a unit enum variant (`SmallTTurn` → `small_t_turn`).
pub fn name_of<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}

const fn col(name: &'static str, path: &'static str, unit: &'static str, digits: usize, get: fn(&TickRecord) -> Cell) -> Column {
    Column { name, path, unit, digits, get }
}

/// Every field of [`TickRecord`], in CSV order (the first 18 are the
/// server's CSV columns as they always were; the others follow).
pub const COLUMNS: &[Column] = &[
    col("t", "t", "s", 3, |r| Cell::Num(r.t)),
    col("x", "truth.x", "m", 5, |r| r.truth.map_or(Cell::Absent, |p| Cell::Num(p.x))),
    col("y", "truth.y", "m", 5, |r| r.truth.map_or(Cell::Absent, |p| Cell::Num(p.y))),
    col("theta", "truth.theta", "rad", 5, |r| r.truth.map_or(Cell::Absent, |p| Cell::Num(p.theta))),
    col("x_est", "estimate.x", "m", 5, |r| Cell::Num(r.estimate.x)),
    col("y_est", "estimate.y", "m", 5, |r| Cell::Num(r.estimate.y)),
    col("theta_est", "estimate.theta", "rad", 5, |r| Cell::Num(r.estimate.theta)),
    col("x_ref", "reference.x", "m", 5, |r| Cell::Num(r.reference.x)),
    col("y_ref", "reference.y", "m", 5, |r| Cell::Num(r.reference.y)),
    col("theta_ref", "reference.theta", "rad", 5, |r| Cell::Num(r.reference.theta)),
    col("v_ref", "reference.v", "m/s", 4, |r| Cell::Num(r.reference.v)),
    col("omega_ref", "reference.omega", "rad/s", 4, |r| Cell::Num(r.reference.omega)),
    col("v_cmd", "command.v", "m/s", 4, |r| Cell::Num(r.command.v)),
    col("omega_cmd", "command.omega", "rad/s", 4, |r| Cell::Num(r.command.omega)),
    col("segment", "segment", "", 0, |r| Cell::Name(name_of(&r.segment))),
    col("fix", "fix", "", 0, |r| Cell::Int(u64::from(r.fix))),
    col("status", "status", "", 0, |r| Cell::Name(name_of(&r.status))),
    col("solve_us", "solve_us", "µs", 1, |r| Cell::Num(r.solve_us)),
    col("t_ref", "reference.t", "s", 3, |r| Cell::Num(r.reference.t)),
    col("v_true", "truth_twist.v", "m/s", 4, |r| r.truth_twist.map_or(Cell::Absent, |w| Cell::Num(w.v))),
    col("omega_true", "truth_twist.omega", "rad/s", 4, |r| r.truth_twist.map_or(Cell::Absent, |w| Cell::Num(w.omega))),
    col("slip", "slip", "", 4, |r| r.slip.map_or(Cell::Absent, Cell::Num)),
    col("control_step", "control_step", "", 0, |r| Cell::Flag(r.control_step)),
    col("iterations", "iterations", "", 0, |r| Cell::Int(u64::from(r.iterations))),
    col("reinitialised", "reinitialised", "", 0, |r| Cell::Flag(r.reinitialised)),
];

/// The CSV header of [`COLUMNS`], after `prefix` columns (say `seq`).
pub fn csv_header(prefix: &[&str]) -> String {
    let mut h: Vec<&str> = prefix.to_vec();
    h.extend(COLUMNS.iter().map(|c| c.name));
    h.join(",")
}

/// One CSV line of `r` (no newline), after `prefix` cells.
pub fn csv_line(prefix: &[String], r: &TickRecord) -> String {
    let mut cells: Vec<String> = prefix.to_vec();
    cells.extend(COLUMNS.iter().map(|c| (c.get)(r).csv(c.digits)));
    cells.join(",")
}

/// The record as one flat JSON object, a member per column.
pub fn flat_json(r: &TickRecord) -> serde_json::Value {
    serde_json::Value::Object(COLUMNS.iter().map(|c| (c.name.to_string(), (c.get)(r).json())).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Pose, Twist};
    use crate::reference::ReferenceSample;

    /// A record with every optional field present.
    fn full() -> TickRecord {
        TickRecord {
            t: 1.25,
            truth: Some(Pose { x: 1.0, y: 2.0, theta: 0.3 }),
            truth_twist: Some(Twist { v: 0.5, omega: 0.1 }),
            estimate: Pose { x: 1.01, y: 1.98, theta: 0.31 },
            reference: ReferenceSample { t: 1.25, x: 1.1, y: 2.1, theta: 0.29, v: 0.5, omega: 0.05 },
            command: Twist { v: 0.49, omega: 0.06 },
            segment: Segment::SmallTTurn,
            fix: 4,
            control_step: true,
            status: ControlStatus::Converged,
            solve_us: 17.5,
            iterations: 3,
            slip: Some(0.02),
            reinitialised: true,
        }
    }

    /// The serde form's leaves, as dotted paths.
    fn leaves(v: &serde_json::Value, prefix: String, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => m.iter().for_each(|(k, v)| leaves(v, if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, out)),
            _ => out.push(prefix),
        }
    }

    #[test]
    fn every_field_of_the_record_is_a_column() {
        // The oracle is serde's own view of the struct: a field added to
        // TickRecord (or to a struct in it) is a leaf here, and must be a
        // column of the table with the same value.
        let r = full();
        let json = serde_json::to_value(r).unwrap();
        let mut paths = Vec::new();
        leaves(&json, String::new(), &mut paths);
        for p in &paths {
            let c = COLUMNS.iter().find(|c| c.path == p).unwrap_or_else(|| panic!("`{p}` of TickRecord is not in record::COLUMNS"));
            let at = p.split('.').fold(&json, |v, k| &v[k]);
            assert_eq!(&(c.get)(&r).json(), at, "column `{}` reads `{p}`", c.name);
        }
        assert_eq!(paths.len(), COLUMNS.len(), "a column reads no field of the record");
        let names: std::collections::HashSet<_> = COLUMNS.iter().map(|c| c.name).collect();
        assert_eq!(names.len(), COLUMNS.len(), "column names are unique");
    }

    #[test]
    fn absent_truth_is_an_empty_cell_not_zero() {
        let r = TickRecord { truth: None, truth_twist: None, slip: None, ..full() };
        let line = csv_line(&[], &r);
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), COLUMNS.len());
        for name in ["x", "y", "theta", "v_true", "omega_true", "slip"] {
            let i = COLUMNS.iter().position(|c| c.name == name).unwrap();
            assert_eq!(cells[i], "", "{name}");
        }
        assert_eq!(flat_json(&r)["x"], serde_json::Value::Null);
    }
}
