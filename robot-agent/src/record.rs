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
