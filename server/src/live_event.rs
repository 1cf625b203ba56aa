//! The events the live WebSocket (`GET /api/v1/live`) sends to dashboards,
//! and that replicas pass to each other over `NOTIFY aros_live`: one
//! typed enum, tagged by `type`, so every sender and the dashboard agree on
//! each event's fields.

use crate::trials::lifecycle::TrialStatus;
use aros_agent::link::{Capabilities, LiveStatus};
use aros_agent::orchard::Segment;
use aros_agent::tracking::TrackingError;
use aros_agent::trial::TickRecord;
use serde::{Deserialize, Serialize};

/// Whether a robot's agent link is up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LinkState {
    Online,
    Offline,
}

/// The writer a [`LiveEvent::Storage`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum StoragePart {
    Latches,
    Telemetry,
}

/// One live event: a WebSocket text message of `GET /api/v1/live`. In
/// the OpenAPI document as the `LiveEvent` component.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum LiveEvent {
    /// A robot's link came up or went down (with why).
    Robot {
        robot_id: i64,
        link: LinkState,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        reason: Option<String>,
    },
    /// An agent introduced itself.
    Hello { robot_id: i64, robot: String, capabilities: Capabilities },
    /// Stored telemetry of a running trial, every sample (25 Hz).
    Samples { robot_id: i64, trial_id: i64, samples: Vec<LiveSample> },
    /// An agent's live state (a few hertz).
    Status { robot_id: i64, live: LiveStatus },
    /// A trial changed state.
    Trial { trial_id: i64, robot_id: Option<i64>, status: TrialStatus, reason: Option<String> },
    /// A robot's e-stop latch was set or released.
    Estop { robot_id: i64, estop: bool },
    /// A robot's teleoperation lease was taken (`driver`) or ended (none).
    Teleop {
        robot_id: i64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        driver: Option<String>,
    },
    /// A message this dashboard sent was refused (sent to it alone): why.
    Refused {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        robot_id: Option<i64>,
        message: String,
    },
    /// This dashboard fell behind and missed `skipped` events: it re-reads
    /// the state it shows (robots, latches, trials).
    Lagged { skipped: u64 },
    /// The database could not store what the service must keep (an e-stop
    /// latch, telemetry): `fault` says why, none once it works again.
    /// E-stops are delivered all the same, and stored when it recovers.
    Storage {
        /// Which writer: the e-stop latches' or the agent link's telemetry.
        part: StoragePart,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fault: Option<String>,
        /// E-stop latches sent to the robots and not stored yet.
        pending_latches: usize,
    },
}

impl LiveEvent {
    /// Logs the events an operator would look for afterwards, with their
    /// ids as fields: a robot's link up or down, a trial's change of state,
    /// an e-stop latched or released, a storage fault, a teleoperation
    /// lease taken or ended. Samples, statuses
    /// and hellos are too many to log.
    pub fn log(&self) {
        match self {
            LiveEvent::Robot { robot_id, link, reason } => {
                tracing::info!(robot_id, link = ?link, reason = reason.as_deref().unwrap_or(""), "robot link")
            }
            LiveEvent::Trial { trial_id, robot_id, status, reason } => {
                tracing::info!(trial_id, robot_id = ?robot_id, status = status.as_str(), reason = reason.as_deref().unwrap_or(""), "trial")
            }
            LiveEvent::Estop { robot_id, estop: true } => tracing::warn!(robot_id, "e-stop latched"),
            LiveEvent::Estop { robot_id, estop: false } => tracing::info!(robot_id, "e-stop released"),
            LiveEvent::Storage { part, fault: Some(f), pending_latches } => tracing::error!(part = ?part, fault = %f, pending_latches, "storage fault"),
            LiveEvent::Storage { part, fault: None, pending_latches } => tracing::info!(part = ?part, pending_latches, "storage recovered"),
            LiveEvent::Teleop { robot_id, driver } => tracing::info!(robot_id, driver = driver.as_deref().unwrap_or(""), "teleoperation lease"),
            LiveEvent::Hello { .. } | LiveEvent::Samples { .. } | LiveEvent::Status { .. } | LiveEvent::Lagged { .. } | LiveEvent::Refused { .. } => {}
        }
    }
}

/// A telemetry sample as the live charts draw it: SI units (m, rad, m/s,
/// rad/s, µs), five decimals; null where the value was not finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LiveSample {
    /// Trial time [s].
    pub t: Option<f64>,
    pub x_est: Option<f64>,
    pub y_est: Option<f64>,
    pub theta_est: Option<f64>,
    /// Tracking error in the robot frame (Eq. 5).
    pub e_x: Option<f64>,
    pub e_y: Option<f64>,
    pub e_theta: Option<f64>,
    pub v_cmd: Option<f64>,
    pub omega_cmd: Option<f64>,
    pub v_ref: Option<f64>,
    pub omega_ref: Option<f64>,
    /// The controller's compute time [µs].
    pub solve_us: Option<f64>,
    pub segment: Segment,
}

impl LiveSample {
    pub fn of(r: &TickRecord) -> Self {
        let e = TrackingError::between(&r.estimate, &r.reference.pose());
        Self {
            t: round(r.t),
            x_est: round(r.estimate.x),
            y_est: round(r.estimate.y),
            theta_est: round(r.estimate.theta),
            e_x: round(e.x),
            e_y: round(e.y),
            e_theta: round(e.theta),
            v_cmd: round(r.command.v),
            omega_cmd: round(r.command.omega),
            v_ref: round(r.reference.v),
            omega_ref: round(r.reference.omega),
            solve_us: round(r.solve_us),
            segment: r.segment,
        }
    }
}

/// Five decimals are plenty for plots and halve the payload (live samples
/// and series alike).
pub(crate) fn round(v: f64) -> Option<f64> {
    v.is_finite().then(|| (v * 1e5).round() / 1e5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aros_agent::record::{Cell, COLUMNS};

    #[test]
    fn a_live_sample_names_the_record_columns_as_the_exports_do() {
        // Every member of a live sample that is a column of the record has
        // the column's name and value (rounded); the rest (e_x, e_y,
        // e_theta) are derived and named for Eq. (5).
        let r = TickRecord {
            t: 3.5,
            truth: None,
            truth_twist: None,
            estimate: aros_agent::geometry::Pose { x: 1.234567, y: -2.5, theta: 0.25 },
            reference: aros_agent::reference::ReferenceSample { t: 3.5, x: 1.3, y: -2.4, theta: 0.2, v: 0.5, omega: 0.1 },
            command: aros_agent::geometry::Twist { v: 0.45, omega: 0.12 },
            segment: Segment::LargeTTurn,
            fix: 4,
            control_step: true,
            status: aros_agent::control::ControlStatus::Converged,
            solve_us: 12.25,
            iterations: 2,
            slip: None,
            reinitialised: false,
        };
        let live = serde_json::to_value(LiveSample::of(&r)).unwrap();
        let members = live.as_object().unwrap();
        let mut shared = 0;
        for (name, v) in members {
            let Some(c) = COLUMNS.iter().find(|c| c.name == name) else {
                assert!(["e_x", "e_y", "e_theta"].contains(&name.as_str()), "live member `{name}` is neither a column nor Eq. (5)");
                continue;
            };
            shared += 1;
            let want = match (c.get)(&r) {
                Cell::Num(x) => serde_json::json!(round(x)),
                other => other.json(),
            };
            assert_eq!(v, &want, "`{name}`");
        }
        assert_eq!(shared, members.len() - 3);
    }
}
