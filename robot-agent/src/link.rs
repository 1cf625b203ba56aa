//! The agent link protocol, version 1: JSON text frames over a WebSocket at
//! `/api/v1/agent`, authenticated with the robot's token.
//!
//! Agent → server: [`AgentMsg`]: `hello` (with the trials the agent holds
//! and the optional features it understands), `telemetry` batches with
//! sequence numbers, `status` (with a trial's end report). Server → agent:
//! [`ServerMsg`]: `ack`, `start_trial` (with the path's orchard), `stop`,
//! `estop`, `release`, `error`, and `ended` for agents that asked for it.
//! Every addition since the first v1 is optional both ways: a plain v1 peer
//! still works.
//!
//! One session per robot: a newer connection with the same token closes the
//! older one (`error`, then close code 4000 with the reason). The robot is
//! online, and takes trials and commands, once the server has read its
//! `hello` (and ended the trials the hello does not hold), or its first
//! other message from a peer that sends no `hello`.
//!
//! **Nothing is lost.** Every sample of a trial has a sequence number from 0.
//! The agent keeps every sample the server has not acknowledged in its
//! on-disk spool and resends them after reconnecting; the server stores
//! (trial, seq) once and acknowledges the highest seq below which it holds
//! everything. A trial runs onboard and keeps running while the link is down.

use crate::control::ControllerParams;
use crate::orchard::Path;
use crate::record::TickRecord;
use serde::{Deserialize, Serialize};

/// The link's route on the server.
pub const PATH: &str = "/api/v1/agent";
pub const PROTOCOL_VERSION: u32 = 1;

/// Largest server → agent message (and frame) the agent accepts [bytes].
/// A `start_trial` carries the whole path, so the server refuses paths whose
/// message would not fit.
pub const MAX_SERVER_MESSAGE: usize = 16 << 20;

/// Largest agent → server message the server accepts [bytes].
pub const MAX_AGENT_MESSAGE: usize = 4 << 20;

/// One telemetry sample on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub seq: u64,
    pub record: TickRecord,
    /// The messages the loop consumed and sent during this tick
    /// ([`crate::raw_input`]); absent from agents that do not record them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<crate::raw_input::RawInput>,
}

/// The agent's live state, sent with every status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LiveStatus {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub fix: u8,
    pub estop: bool,
    pub trial_id: Option<i64>,
    /// Fraction of the current trial done.
    pub progress: f64,
    /// Latest tracking errors (x_e, y_e, θ_e) and command, for dashboards.
    pub error: [f64; 3],
    pub command: [f64; 2],
    pub reference: [f64; 2],
    pub solve_us: f64,
    /// Trial time of the latest sample [s]; optional on the wire (0 when absent).
    #[serde(default)]
    pub t: f64,
    /// The reference pose being tracked (x_r, y_r, θ_r), map frame; optional.
    #[serde(default)]
    pub target: [f64; 3],
    /// A fault the operator must see, e.g. the spool cannot be written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// The robot's health ([`crate::health`]); optional on the wire.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub health: Option<Box<crate::health::Health>>,
    /// The fix's RTK hold, each sensor's age and the estimate's σ
    /// ([`crate::localizer::Sensing`]); optional on the wire.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensing: Option<Box<crate::localizer::Sensing>>,
    /// Present while a driver teleoperates the robot; `command` is then the
    /// twist sent to the motors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<crate::standby::DriveStatus>,
}

impl LiveStatus {
    /// A robot at the map's origin, idle, with nothing measured yet.
    pub fn idle() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            fix: 0,
            estop: false,
            trial_id: None,
            progress: 0.0,
            error: [0.0; 3],
            command: [0.0; 2],
            reference: [0.0; 2],
            solve_us: 0.0,
            t: 0.0,
            target: [0.0; 3],
            fault: None,
            health: None,
            sensing: None,
            drive: None,
        }
    }
}

/// Lifecycle state of a trial as the agent reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialState {
    Running,
    Completed,
    Stopped,
    Failed,
    /// The agent restarted mid-trial and could not resume it: every sample
    /// it spooled is delivered, but the run ended early.
    Interrupted,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum AgentMsg {
    Hello {
        protocol: u32,
        robot: String,
        capabilities: Capabilities,
        /// The trials this agent holds (running, or spooled and not yet
        /// fully acknowledged). The server marks the robot's other queued
        /// or running trials `interrupted`. Absent: no reconciliation.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        trials: Option<Vec<i64>>,
    },
    Telemetry {
        trial_id: i64,
        samples: Vec<Sample>,
    },
    Status {
        live: LiveStatus,
        /// Set when a trial changed state.
        trial: Option<TrialReport>,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Capabilities {
    pub controllers: Vec<String>,
    pub motors: String,
    pub time_scale: f64,
    /// Optional protocol features the agent understands, e.g.
    /// [`FEATURE_ENDED`]. The server sends a feature's messages only to
    /// agents that list it, so a plain v1 peer never sees them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub features: Vec<String>,
}

/// The agent understands [`ServerMsg::Ended`].
pub const FEATURE_ENDED: &str = "ended";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialReport {
    pub trial_id: i64,
    pub state: TrialState,
    /// Total samples of the trial (set when it ended).
    pub total_samples: Option<u64>,
    pub reason: Option<String>,
    /// The safety stop that ended it, when one did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<crate::trial::SafetyStop>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    /// Every sample with seq ≤ `upto` of `trial_id` is stored.
    Ack {
        trial_id: i64,
        upto: u64,
    },
    StartTrial {
        trial_id: i64,
        path: Box<Path>,
        controller: Box<ControllerParams>,
        seed: u64,
        terrain: crate::sim::TerrainKind,
        plant: crate::sim::PlantKind,
        /// The path's orchard: the world a simulated robot drives in, and its
        /// map frame. Absent: the path has none (the demo orchard is used).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        orchard: Option<Box<crate::orchard::Orchard>>,
    },
    Stop {
        trial_id: i64,
    },
    /// The server holds the trial's end report and every sample: the agent
    /// may forget it. Sent after the `ack` of its last sample, and only to
    /// agents whose hello lists [`FEATURE_ENDED`]; an agent that never sees
    /// it resends the report, which is answered again.
    Ended {
        trial_id: i64,
    },
    Estop,
    Release,
    /// A driver's twist (teleoperation): `v` [m/s], `omega` [rad/s], capped
    /// by the agent at its own limits and at `max_v`, `max_omega` (the
    /// robot's settings `teleop_max_v`, `teleop_max_omega`). Ignored during
    /// a trial and while the e-stop is latched; zero within the deadman
    /// time of the last one ([`crate::teleop`]).
    Teleop {
        v: f64,
        omega: f64,
        max_v: f64,
        max_omega: f64,
    },
    /// The drive ended (the lease was released or broken, its driver's
    /// dashboard closed): zero now.
    TeleopEnd,
    /// The server could not store what it was sent about `trial_id` now
    /// (its database is down, locked or full): nothing of it was stored
    /// past the last `ack`. The agent sends again, after `after_ms`,
    /// everything of the trial not acknowledged (its end report too),
    /// without reconnecting. `message` says why.
    Retry {
        trial_id: i64,
        after_ms: u64,
        message: String,
    },
    /// The server refuses the link (bad protocol, unknown robot).
    Error {
        message: String,
    },
}
