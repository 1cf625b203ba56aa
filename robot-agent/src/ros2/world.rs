//! `Ros2World`: a ROS 2 base as the onboard loop's [`World`], for one
//! trial. Time is the wall clock from the trial's start; the loop waits
//! for it. Commands go out on the bridge's `/cmd_vel`; wheel odometry,
//! the IMU and GNSS are the bridge's newest messages, each handed to the
//! loop once. A sensor whose newest message (or, if none came, the
//! bridge's start) is older than the timeout is reported silent, and the
//! loop stops the robot. Dropping the world publishes a zero twist. There
//! is no ground truth.

use super::bridge::Ros2Bridge;
use crate::geometry::Twist;
use crate::motors::Motors;
use crate::raw_input::{RawInput, RawMsg};
use crate::sensors::gnss::{GnssObservation, GnssReading};
use crate::sensors::imu::ImuSample;
use crate::world::{Clock, SensorFault, Sensors, World};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub struct Ros2World {
    bridge: Arc<Ros2Bridge>,
    t0: Instant,
    seen_odom: u64,
    seen_imu: u64,
    seen_gnss: u64,
    seen_battery: u64,
    /// The raw record, when kept ([`World::record_inputs`]).
    inputs: Option<Vec<RawInput>>,
}

impl Ros2World {
    /// A trial's world, its clock starting now.
    pub fn new(bridge: Arc<Ros2Bridge>) -> Self {
        Self { bridge, t0: Instant::now(), seen_odom: 0, seen_imu: 0, seen_gnss: 0, seen_battery: 0, inputs: None }
    }

    fn since_t0(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.t0).as_secs_f64()
    }

    /// Keeps `msg`, which arrived at `at`, when recording.
    fn keep(&mut self, at: Instant, msg: Option<RawMsg>) {
        let (t, arrived) = (self.t0.elapsed().as_secs_f64(), self.since_t0(at));
        if let (Some(r), Some(msg)) = (&mut self.inputs, msg) {
            r.push(RawInput { t, arrived, msg });
        }
    }
}

impl Drop for Ros2World {
    fn drop(&mut self) {
        self.bridge.halt();
    }
}

impl Motors for Ros2World {
    fn command(&mut self, cmd: Twist) {
        let sent = self.bridge.command(cmd);
        self.keep(Instant::now(), Some(sent));
    }
    fn odometry(&mut self, _t: f64) -> Option<Twist> {
        let (at, value, msg) = {
            let s = self.bridge.state();
            let o = s.odom.as_ref().filter(|o| o.seq > self.seen_odom)?;
            self.seen_odom = o.seq;
            (o.at, o.value, self.inputs.is_some().then(|| s.messages.odom.clone().map(|m| RawMsg::Odom(Box::new(m)))).flatten())
        };
        self.keep(at, msg);
        Some(value)
    }
}

impl Sensors for Ros2World {
    fn imu(&mut self, _dt: f64) -> Option<ImuSample> {
        let (at, value, msg) = {
            let s = self.bridge.state();
            let i = s.imu.as_ref().filter(|i| i.seq > self.seen_imu)?;
            self.seen_imu = i.seq;
            (i.at, i.value, self.inputs.is_some().then(|| s.messages.imu.clone().map(|m| RawMsg::Imu(Box::new(m)))).flatten())
        };
        self.keep(at, msg);
        Some(value)
    }
    fn gnss(&mut self) -> Option<GnssReading> {
        let (t, seq, observation, fix) = {
            let s = self.bridge.state();
            let g = s.gnss.as_ref().filter(|g| g.seq > self.seen_gnss)?;
            (g.at, g.seq, g.value.clone(), s.messages.fix.clone())
        };
        self.seen_gnss = seq;
        let valid_t = self.since_t0(t);
        let msg = match (&observation, fix) {
            (GnssObservation::Gga(sentence), _) => Some(RawMsg::Gga { valid_t, sentence: sentence.clone() }),
            (GnssObservation::Geodetic { .. }, fix) => fix.map(|fix| RawMsg::Fix { valid_t, fix }),
        };
        self.keep(t, msg);
        Some(GnssReading { t: valid_t, observation })
    }
    fn sensor_fault(&self, timeout_s: f64) -> Option<SensorFault> {
        let s = self.bridge.state();
        let silent = |at: Option<Instant>| at.unwrap_or(self.bridge.started).elapsed().as_secs_f64() > timeout_s;
        if silent(s.odom.as_ref().map(|o| o.at)) {
            Some(SensorFault::OdometrySilent)
        } else if silent(s.imu.as_ref().map(|i| i.at)) {
            Some(SensorFault::ImuSilent)
        } else {
            None
        }
    }
}

impl World for Ros2World {
    fn now(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }
    fn advance_to(&mut self, t: f64) {
        let target = self.t0 + Duration::from_secs_f64(t.max(0.0));
        let now = Instant::now();
        if target > now {
            std::thread::sleep(target - now);
        }
    }
    fn clock(&self) -> Clock {
        Clock::Wall
    }
    fn record_inputs(&mut self) {
        self.inputs.get_or_insert_with(Vec::new);
    }
    fn take_inputs(&mut self) -> Vec<RawInput> {
        // Battery readings are the health's, not the loop's: each new one is kept as it is seen.
        let battery = {
            let s = self.bridge.state();
            s.battery.as_ref().filter(|b| b.seq > self.seen_battery).map(|b| (b.at, b.seq, s.messages.battery.clone()))
        };
        if let Some((at, seq, msg)) = battery {
            self.seen_battery = seq;
            self.keep(at, msg.map(RawMsg::Battery));
        }
        self.inputs.as_mut().map(std::mem::take).unwrap_or_default()
    }
}
