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
    pub truth: Pose,
    pub truth_twist: Twist,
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
    /// Mean absolute wheel slip.
    pub slip: f64,
    /// True when this tick's control step re-initialised a tube's nominal
    /// state (TBNMPC, MPSMC); absent in records of older agents.
    #[serde(default)]
    pub reinitialised: bool,
}
