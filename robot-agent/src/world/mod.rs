//! The world the onboard loop runs in: the robot's hardware and its clock,
//! behind small traits, so one loop ([`crate::trial::TrialRunner`]) drives
//! a simulated robot and a real one alike.
//!
//! * [`Motors`](crate::motors::Motors): (v, ω) commands at 25 Hz, wheel
//!   encoder counts at the EKF's 14 Hz.
//! * [`Sensors`]: the IMU at the EKF's rate and GNSS sentences as they come.
//! * [`World`]: both, plus the clock: [`World::advance_to`] brings the world
//!   to a time (a simulation integrates its physics, a real robot waits).
//!
//! The loop never sees ground truth. A simulated world offers it only
//! through [`World::ground_truth`], which the loop copies into its records
//! for the metrics and never reads; a real robot has none.

pub mod sim;

pub use sim::SimWorld;

use crate::geometry::{Pose, Twist};
use crate::motors::Motors;
use crate::sensors::imu::ImuSample;

/// What the robot's sensors give the loop.
pub trait Sensors {
    /// The IMU's reading at the current time (yaw rate, and yaw as the UM7
    /// reports it); `dt` is the time since the previous reading [s].
    fn imu(&mut self, dt: f64) -> ImuSample;
    /// The newest NMEA GGA sentence since the last call, with its time of
    /// validity [s on the loop's clock]; None when none arrived.
    fn gnss(&mut self) -> Option<(f64, String)>;
}

/// The simulator's truth at the current time, for the records only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    pub pose: Pose,
    pub twist: Twist,
    /// Mean absolute wheel slip.
    pub slip: f64,
}

/// A robot and its clock.
pub trait World: Motors + Sensors {
    /// The world's time [s since the trial began].
    fn now(&self) -> f64;
    /// Brings the world to time `t` ≥ [`World::now`]: physics for a
    /// simulation, a wait for a real robot.
    fn advance_to(&mut self, t: f64);
    /// The simulator's side channel; None for a real robot.
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }
}
