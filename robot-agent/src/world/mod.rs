//! The world the onboard loop runs in: the robot's hardware and its clock,
//! behind small traits, so one loop ([`crate::trial::TrialRunner`]) drives
//! a simulated robot and a real one alike.
//!
//! * [`Motors`](crate::motors::Motors): (v, ω) commands at 25 Hz, wheel
//!   odometry at the EKF's 14 Hz.
//! * [`Sensors`]: the IMU at the EKF's rate, GNSS observations as they
//!   come, and whether a sensor has gone silent.
//! * [`World`]: both, plus the clock: [`World::advance_to`] brings the world
//!   to a time (a simulation integrates its physics, a real robot waits for
//!   the wall clock), and [`World::clock`] says which.
//!
//! The loop never sees ground truth. A simulated world offers it only
//! through [`World::ground_truth`], which the loop copies into its records
//! for the metrics and never reads; a real robot has none.
//!
//! Worlds: [`SimWorld`] (the mock robot) and, for a ROS 2 base,
//! `crate::ros2::Ros2World`.

pub mod sim;

pub use sim::SimWorld;

use crate::geometry::{Pose, Twist};
use crate::motors::Motors;
use crate::sensors::gnss::GnssReading;
use crate::sensors::imu::ImuSample;
use serde::{Deserialize, Serialize};

/// A sensor that stopped reporting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorFault {
    /// No wheel odometry (a base's `/odom`) within the timeout.
    OdometrySilent,
    /// No IMU reading (`/imu/data`) within the timeout.
    ImuSilent,
}

impl std::fmt::Display for SensorFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::OdometrySilent => "wheel odometry is silent",
            Self::ImuSilent => "the IMU is silent",
        })
    }
}

/// What the robot's sensors give the loop.
pub trait Sensors {
    /// The IMU's newest reading at the current time (yaw rate, and yaw when
    /// the IMU estimates it); `dt` is the time since the previous call [s].
    /// None when there is none yet.
    fn imu(&mut self, dt: f64) -> Option<ImuSample>;
    /// The newest GNSS observation since the last call, with its time of
    /// validity on the loop's clock; None when none arrived.
    fn gnss(&mut self) -> Option<GnssReading>;
    /// A sensor silent for longer than `timeout_s` [s], if one is. A
    /// simulated world's sensors never fall silent.
    fn sensor_fault(&self, _timeout_s: f64) -> Option<SensorFault> {
        None
    }
}

/// The simulator's truth at the current time, for the records only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    pub pose: Pose,
    pub twist: Twist,
    /// Mean absolute wheel slip.
    pub slip: f64,
}

/// Whose clock a world runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// Simulated time: it moves only when the loop advances it, as fast or
    /// as slowly as the caller likes.
    Simulated,
    /// The wall clock: time passes whether the loop runs or not, and
    /// [`World::advance_to`] waits for it.
    Wall,
}

/// A robot and its clock.
pub trait World: Motors + Sensors {
    /// The world's time [s since the trial began].
    fn now(&self) -> f64;
    /// Brings the world to time `t` ≥ [`World::now`]: physics for a
    /// simulation, a wait for a real robot.
    fn advance_to(&mut self, t: f64);
    /// Whose clock this is.
    fn clock(&self) -> Clock {
        Clock::Simulated
    }
    /// The simulator's side channel; None for a real robot.
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }
    /// No one commands the motors any longer (a drive ended): a simulated
    /// robot is parked; a real base keeps its own brakes.
    fn park(&mut self) {}
    /// From now on, keep every message the loop consumes and every
    /// command it sends ([`crate::raw_input`]) for [`World::take_inputs`].
    fn record_inputs(&mut self) {}
    /// The messages kept since the last call, in the order the loop took
    /// them; none unless [`World::record_inputs`] was called.
    fn take_inputs(&mut self) -> Vec<crate::raw_input::RawInput> {
        Vec::new()
    }
}

impl<W: World + ?Sized> Motors for Box<W> {
    fn command(&mut self, cmd: Twist) {
        (**self).command(cmd)
    }
    fn odometry(&mut self, t: f64) -> Option<Twist> {
        (**self).odometry(t)
    }
}

impl<W: World + ?Sized> Sensors for Box<W> {
    fn imu(&mut self, dt: f64) -> Option<ImuSample> {
        (**self).imu(dt)
    }
    fn gnss(&mut self) -> Option<GnssReading> {
        (**self).gnss()
    }
    fn sensor_fault(&self, timeout_s: f64) -> Option<SensorFault> {
        (**self).sensor_fault(timeout_s)
    }
}

impl<W: World + ?Sized> World for Box<W> {
    fn now(&self) -> f64 {
        (**self).now()
    }
    fn advance_to(&mut self, t: f64) {
        (**self).advance_to(t)
    }
    fn clock(&self) -> Clock {
        (**self).clock()
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        (**self).ground_truth()
    }
    fn park(&mut self) {
        (**self).park()
    }
    fn record_inputs(&mut self) {
        (**self).record_inputs()
    }
    fn take_inputs(&mut self) -> Vec<crate::raw_input::RawInput> {
        (**self).take_inputs()
    }
}
