//! The raw record: every message the onboard loop consumed (wheel
//! odometry, IMU, GNSS), every battery reading, and every command it sent,
//! as ROS 2 messages with their own header stamps and the loop's times.
//!
//! A trial's 25 Hz record ([`crate::record::TickRecord`]) holds what the
//! loop made of its inputs: the estimate, the reference, the command. The
//! raw record holds the inputs themselves, so that localization can be run
//! again on field data with other settings (`aros-agent reestimate`), and a
//! real robot, which has no ground truth, keeps its raw GNSS track as the
//! one independent reference. A base's messages are kept whole, as they
//! came (covariances included); a simulated robot's sensors are written as
//! the messages a base would send ([`SimInputs`]).
//!
//! Each tick's inputs travel with that tick's sample ([`crate::link::Sample`]):
//! the same spool, acknowledgements and exactly-once storage as telemetry.
//!
//! [`Replay`] plays a raw record back as a [`crate::world::World`]'s sensors,
//! through the same conversions ([`crate::ros2_convert`]) the live loop uses.

use crate::geometry::Twist;
use crate::ros2_convert;
use crate::ros2_msgs as msgs;
use crate::sensors::gnss::{GnssObservation, GnssReading};
use crate::sensors::imu::ImuSample;
use serde::{Deserialize, Serialize};

/// One message, with when the loop took it (or sent it) and when it
/// arrived at the agent, both in seconds on the trial's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawInput {
    /// When the loop consumed it, or published it [s].
    pub t: f64,
    /// When the agent received it [s]; a command's is its `t`.
    pub arrived: f64,
    #[serde(flatten)]
    pub msg: RawMsg,
}

/// The message, by the topic it is recorded on. On the link, in the spool
/// and in storage it is its CDR (ROS 2's own serialisation, as
/// [`msgs::to_cdr`] writes it), base64 in JSON ([`Wire`]): lossless, NaN
/// included, which a base's `BatteryState` uses for every unknown quantity
/// and JSON cannot carry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Wire", into = "Wire")]
pub enum RawMsg {
    /// `/odom`, `nav_msgs/msg/Odometry`.
    Odom(Box<msgs::Odometry>),
    /// `/imu/data`, `sensor_msgs/msg/Imu`.
    Imu(Box<msgs::Imu>),
    /// `/fix`, `sensor_msgs/msg/NavSatFix`, with its time of validity on
    /// the trial's clock (a base's is its arrival).
    Fix { valid_t: f64, fix: msgs::NavSatFix },
    /// An NMEA GGA sentence straight from the receiver (or the simulated
    /// one), with its time of validity on the trial's clock; its own stamp
    /// is the sentence's UTC time.
    Gga { valid_t: f64, sentence: String },
    /// `/battery_state`, `sensor_msgs/msg/BatteryState`.
    Battery(msgs::BatteryState),
    /// `/cmd_vel` as published, `geometry_msgs/msg/Twist`.
    CmdVel(msgs::Twist),
    /// `/cmd_vel` as published, `geometry_msgs/msg/TwistStamped`.
    CmdVelStamped(msgs::TwistStamped),
}

/// Which message a [`Wire`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Kind {
    Odom,
    Imu,
    Fix,
    Gga,
    Battery,
    CmdVel,
    CmdVelStamped,
}

/// A [`RawMsg`] as JSON: its kind, its CDR in base64, and the GNSS
/// variants' time of validity (and a GGA's sentence, as text).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Wire {
    topic: Kind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    valid_t: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    sentence: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cdr: Option<String>,
}

/// Why a raw message on the wire is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("raw input `{0:?}`: `{1}` is missing")]
    Missing(&'static str, &'static str),
    #[error("raw input: `cdr` is not base64: {0}")]
    Base64(String),
    #[error("raw input: its CDR is not the message: {0}")]
    Cdr(String),
}

impl From<RawMsg> for Wire {
    fn from(m: RawMsg) -> Self {
        use base64::Engine;
        let cdr = |bytes: Result<Vec<u8>, cdr_encoding::Error>| bytes.ok().map(|b| base64::engine::general_purpose::STANDARD.encode(b));
        let w = |topic, c| Wire { topic, valid_t: None, sentence: None, cdr: c };
        match m {
            RawMsg::Odom(x) => w(Kind::Odom, cdr(msgs::to_cdr(&x))),
            RawMsg::Imu(x) => w(Kind::Imu, cdr(msgs::to_cdr(&x))),
            RawMsg::Fix { valid_t, fix } => Wire { valid_t: Some(valid_t), ..w(Kind::Fix, cdr(msgs::to_cdr(&fix))) },
            RawMsg::Gga { valid_t, sentence } => Wire { valid_t: Some(valid_t), sentence: Some(sentence), ..w(Kind::Gga, None) },
            RawMsg::Battery(x) => w(Kind::Battery, cdr(msgs::to_cdr(&x))),
            RawMsg::CmdVel(x) => w(Kind::CmdVel, cdr(msgs::to_cdr(&x))),
            RawMsg::CmdVelStamped(x) => w(Kind::CmdVelStamped, cdr(msgs::to_cdr(&x))),
        }
    }
}

impl TryFrom<Wire> for RawMsg {
    type Error = WireError;
    fn try_from(w: Wire) -> Result<Self, WireError> {
        use base64::Engine;
        let kind = w.topic;
        let bytes = || -> Result<Vec<u8>, WireError> {
            let text = w.cdr.as_deref().ok_or(WireError::Missing(kind.name(), "cdr"))?;
            base64::engine::general_purpose::STANDARD.decode(text).map_err(|e| WireError::Base64(e.to_string()))
        };
        fn de<T: serde::de::DeserializeOwned>(b: Vec<u8>) -> Result<T, WireError> {
            msgs::from_cdr::<T>(&b).map_err(|e| WireError::Cdr(e.to_string()))
        }
        let valid_t = || w.valid_t.ok_or(WireError::Missing(kind.name(), "valid_t"));
        Ok(match kind {
            Kind::Odom => RawMsg::Odom(Box::new(de(bytes()?)?)),
            Kind::Imu => RawMsg::Imu(Box::new(de(bytes()?)?)),
            Kind::Fix => RawMsg::Fix { valid_t: valid_t()?, fix: de(bytes()?)? },
            Kind::Gga => RawMsg::Gga { valid_t: valid_t()?, sentence: w.sentence.clone().ok_or(WireError::Missing(kind.name(), "sentence"))? },
            Kind::Battery => RawMsg::Battery(de(bytes()?)?),
            Kind::CmdVel => RawMsg::CmdVel(de(bytes()?)?),
            Kind::CmdVelStamped => RawMsg::CmdVelStamped(de(bytes()?)?),
        })
    }
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Odom => "odom",
            Kind::Imu => "imu",
            Kind::Fix => "fix",
            Kind::Gga => "gga",
            Kind::Battery => "battery",
            Kind::CmdVel => "cmd_vel",
            Kind::CmdVelStamped => "cmd_vel_stamped",
        }
    }
}

impl RawMsg {
    /// The topic it is recorded on.
    pub fn topic(&self) -> &'static str {
        match self {
            Self::Odom(_) => "/odom",
            Self::Imu(_) => "/imu/data",
            Self::Fix { .. } => "/fix",
            Self::Gga { .. } => "/nmea_sentence",
            Self::Battery(_) => "/battery_state",
            Self::CmdVel(_) | Self::CmdVelStamped(_) => "/cmd_vel",
        }
    }

    /// The header stamp [s], for the messages that have one.
    pub fn stamp(&self) -> Option<f64> {
        match self {
            Self::Odom(m) => Some(m.header.stamp.as_secs()),
            Self::Imu(m) => Some(m.header.stamp.as_secs()),
            Self::Fix { fix, .. } => Some(fix.header.stamp.as_secs()),
            Self::Battery(m) => Some(m.header.stamp.as_secs()),
            Self::CmdVelStamped(m) => Some(m.header.stamp.as_secs()),
            Self::Gga { .. } | Self::CmdVel(_) => None,
        }
    }
}

/// A simulated robot's sensors written as a base's messages: wheel
/// odometry as `nav_msgs/Odometry` in `odom` (its pose dead-reckoned from
/// the wheels, as a base's is), the IMU as `sensor_msgs/Imu` (REP-145:
/// orientation covariance −1 when it has no yaw; linear acceleration not
/// measured), stamped with the trial's clock.
#[derive(Debug, Clone, Default)]
pub struct SimInputs {
    inputs: Vec<RawInput>,
    /// The dead-reckoned odometry pose and when it was last integrated.
    odom: crate::geometry::Pose,
    odom_t: Option<f64>,
}

fn header(t: f64, frame: &str) -> msgs::Header {
    msgs::Header { stamp: msgs::Time::from_secs(t), frame_id: frame.to_string() }
}

impl SimInputs {
    pub fn odometry(&mut self, t: f64, w: Twist) {
        if let Some(t0) = self.odom_t {
            let dt = t - t0;
            let th = self.odom.theta + 0.5 * w.omega * dt;
            self.odom.x += w.v * dt * th.cos();
            self.odom.y += w.v * dt * th.sin();
            self.odom.theta = crate::geometry::wrap_angle(self.odom.theta + w.omega * dt);
        }
        self.odom_t = Some(t);
        let p = self.odom;
        let m = msgs::Odometry {
            header: header(t, "odom"),
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose { position: msgs::Vector3 { x: p.x, y: p.y, z: 0.0 }, orientation: msgs::Quaternion::from_yaw(p.theta) },
                covariance: msgs::Covariance6::default(),
            },
            twist: msgs::TwistWithCovariance { twist: ros2_convert::twist_msg(w), covariance: msgs::Covariance6::default() },
        };
        self.inputs.push(RawInput { t, arrived: t, msg: RawMsg::Odom(Box::new(m)) });
    }

    pub fn imu(&mut self, t: f64, s: ImuSample) {
        let mut unknown = [0.0; 9];
        unknown[0] = -1.0;
        let m = msgs::Imu {
            header: header(t, "imu_link"),
            orientation: s.yaw.map_or(msgs::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }, msgs::Quaternion::from_yaw),
            orientation_covariance: if s.yaw.is_some() { [0.0; 9] } else { unknown },
            angular_velocity: msgs::Vector3 { z: s.yaw_rate, ..Default::default() },
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: msgs::Vector3::default(),
            linear_acceleration_covariance: unknown,
        };
        self.inputs.push(RawInput { t, arrived: t, msg: RawMsg::Imu(Box::new(m)) });
    }

    pub fn gnss(&mut self, t: f64, g: &GnssReading) {
        push_gnss(&mut self.inputs, t, t, g);
    }

    pub fn command(&mut self, t: f64, cmd: Twist) {
        self.inputs.push(RawInput { t, arrived: t, msg: RawMsg::CmdVel(ros2_convert::twist_msg(cmd)) });
    }

    /// The messages recorded since the last call.
    pub fn take(&mut self) -> Vec<RawInput> {
        std::mem::take(&mut self.inputs)
    }
}

/// Records a GNSS reading as its own message: a GGA sentence as it came,
/// a geodetic fix as the `NavSatFix` `fix` it was decoded from.
pub fn push_gnss(out: &mut Vec<RawInput>, t: f64, arrived: f64, g: &GnssReading) {
    if let GnssObservation::Gga(s) = &g.observation {
        out.push(RawInput { t, arrived, msg: RawMsg::Gga { valid_t: g.t, sentence: s.clone() } });
    }
}

/// Why a raw record cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("the record has no raw inputs (it was recorded without them, or by an agent that did not record them)")]
    Empty,
    #[error("the record has no wheel odometry (/odom)")]
    NoOdometry,
}

/// A raw record played back as the loop's sensors: each message is handed
/// out once, at the time the loop consumed it.
#[derive(Debug, Clone)]
pub struct Replay {
    odom: Vec<(f64, Twist)>,
    imu: Vec<(f64, ImuSample)>,
    gnss: Vec<(f64, GnssReading)>,
    next: [usize; 3],
    now: f64,
}

impl Replay {
    /// From a record's inputs in the order the loop took them. Messages
    /// the live loop would have refused are skipped as it skipped them.
    pub fn new(inputs: &[RawInput]) -> Result<Self, ReplayError> {
        if inputs.is_empty() {
            return Err(ReplayError::Empty);
        }
        let (mut odom, mut imu, mut gnss) = (Vec::new(), Vec::new(), Vec::new());
        for i in inputs {
            match &i.msg {
                RawMsg::Odom(m) => odom.extend(ros2_convert::odometry_twist(m).ok().map(|w| (i.t, w))),
                RawMsg::Imu(m) => imu.extend(ros2_convert::imu_sample(m).ok().map(|s| (i.t, s))),
                RawMsg::Fix { valid_t, fix } => {
                    gnss.extend(ros2_convert::navsat_observation(fix).ok().map(|o| (i.t, GnssReading { t: *valid_t, observation: o })))
                }
                RawMsg::Gga { valid_t, sentence } => gnss.push((i.t, GnssReading { t: *valid_t, observation: GnssObservation::Gga(sentence.clone()) })),
                RawMsg::Battery(_) | RawMsg::CmdVel(_) | RawMsg::CmdVelStamped(_) => {}
            }
        }
        if odom.is_empty() {
            return Err(ReplayError::NoOdometry);
        }
        Ok(Self { odom, imu, gnss, next: [0; 3], now: 0.0 })
    }

    /// Brings the replay to time `t` [s].
    pub fn advance_to(&mut self, t: f64) {
        self.now = t;
    }

    /// The last consumption time in the record [s].
    pub fn end(&self) -> f64 {
        [self.odom.last().map(|o| o.0), self.imu.last().map(|o| o.0), self.gnss.last().map(|o| o.0)].into_iter().flatten().fold(0.0, f64::max)
    }

    fn due<T: Clone>(list: &[(f64, T)], next: &mut usize, now: f64) -> Option<T> {
        // Half a millisecond of slack: the loop's times are whole milliseconds.
        let mut out = None;
        while list.get(*next).is_some_and(|(t, _)| *t <= now + 5e-4) {
            out = Some(list[*next].1.clone());
            *next += 1;
        }
        out
    }
}

impl crate::motors::Motors for Replay {
    fn command(&mut self, _cmd: Twist) {}
    fn odometry(&mut self, _t: f64) -> Option<Twist> {
        Self::due(&self.odom, &mut self.next[0], self.now)
    }
}

impl crate::world::Sensors for Replay {
    fn imu(&mut self, _dt: f64) -> Option<ImuSample> {
        Self::due(&self.imu, &mut self.next[1], self.now)
    }
    fn gnss(&mut self) -> Option<GnssReading> {
        Self::due(&self.gnss, &mut self.next[2], self.now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_sensors_convert_back_to_what_the_loop_consumed() {
        let mut s = SimInputs::default();
        s.odometry(0.0, Twist::new(0.5, 0.1));
        s.odometry(0.1, Twist::new(0.5, 0.1));
        s.imu(0.1, ImuSample { yaw_rate: 0.1, yaw: Some(0.3) });
        s.imu(0.2, ImuSample { yaw_rate: -0.2, yaw: None });
        s.command(0.12, Twist::new(0.4, -0.05));
        let inputs = s.take();
        assert_eq!(inputs.len(), 5);
        let RawMsg::Odom(o) = &inputs[1].msg else { panic!() };
        assert!((o.pose.pose.position.x - 0.05).abs() < 1e-4, "dead-reckoned 0.1 s at 0.5 m/s");
        let mut r = Replay::new(&inputs).unwrap();
        r.advance_to(0.1);
        use crate::motors::Motors;
        use crate::world::Sensors;
        assert_eq!(r.odometry(0.1), Some(Twist::new(0.5, 0.1)), "both odometry messages due by 0.1 s: the newest");
        let i = r.imu(0.0).unwrap();
        assert_eq!(i.yaw_rate, 0.1);
        assert!((i.yaw.unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(r.imu(0.0), None, "handed out once");
        r.advance_to(0.2);
        assert_eq!(r.imu(0.0), Some(ImuSample { yaw_rate: -0.2, yaw: None }), "REP-145 −1: no yaw");
        let json = serde_json::to_string(&inputs[4]).unwrap();
        assert!(json.contains(r#""topic":"cmd_vel""#) && json.contains(r#""cdr":""#), "{json}");
        assert_eq!(serde_json::from_str::<RawInput>(&json).unwrap(), inputs[4]);
    }

    /// A base's battery reports unknown quantities as NaN: they come back
    /// NaN through the link's JSON (its CDR), never `null`.
    #[test]
    fn nan_survives_the_wire() {
        let b = msgs::BatteryState {
            header: msgs::Header::default(),
            voltage: 25.2,
            temperature: f32::NAN,
            current: -8.0,
            charge: f32::NAN,
            capacity: f32::NAN,
            design_capacity: 40.0,
            percentage: 0.8,
            power_supply_status: 2,
            power_supply_health: 1,
            power_supply_technology: 2,
            present: true,
            cell_voltage: vec![],
            cell_temperature: vec![],
            location: "base".into(),
            serial_number: String::new(),
        };
        let i = RawInput { t: 1.0, arrived: 0.99, msg: RawMsg::Battery(b) };
        let json = serde_json::to_string(&i).unwrap();
        assert!(!json.contains("null"), "{json}");
        let back: RawInput = serde_json::from_str(&json).unwrap();
        let RawMsg::Battery(b) = back.msg else { panic!("{json}") };
        assert!(b.temperature.is_nan() && b.charge.is_nan() && b.voltage == 25.2 && b.percentage == 0.8);
        let bad = r#"{"t":0,"arrived":0,"topic":"odom","cdr":"AAEAAA=="}"#;
        assert!(serde_json::from_str::<RawInput>(bad).unwrap_err().to_string().contains("CDR is not the message"));
        let missing = r#"{"t":0,"arrived":0,"topic":"fix"}"#;
        assert!(serde_json::from_str::<RawInput>(missing).unwrap_err().to_string().contains("`valid_t` is missing"));
    }

    #[test]
    fn a_record_without_inputs_or_odometry_is_refused_by_name() {
        assert_eq!(Replay::new(&[]).unwrap_err(), ReplayError::Empty);
        let mut s = SimInputs::default();
        s.command(0.0, Twist::ZERO);
        assert_eq!(Replay::new(&s.take()).unwrap_err(), ReplayError::NoOdometry);
    }
}
