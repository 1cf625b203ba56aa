//! MCAP export of a trial in the ROS 2 profile: what `ros2 bag play`,
//! rosbag2's MCAP storage and Foxglove open. Messages are CDR with
//! `ros2msg` schemas (ROS 2's own definitions, [`aros_agent::ros2_schema`]);
//! Foxglove's well-known types are JSON on channels of their own, with the
//! schemas Foxglove publishes (`@foxglove/schemas` 2.1.0, `foxglove/`).
//! Chunks are zstd-compressed; the summary has the chunk and message
//! indexes and the statistics.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/aros/odometry` | `nav_msgs/msg/Odometry` | the EKF estimate, `map` → `base_link`; twist from successive estimates (base_link) |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | `map` → `base_link`, from the estimate |
//! | `/cmd_vel` | `geometry_msgs/msg/Twist` | the command sent to the motors |
//! | `/aros/reference` | `geometry_msgs/msg/PoseStamped` | the reference pose tracked (`map`) |
//! | `/aros/tracking_error` | `aros_msgs/msg/TrackingError` | x_e, y_e, θ_e of Eq. (5), v_r, ω_r, segment, controller status and solve time |
//! | `/aros/ground_truth` | `nav_msgs/msg/Odometry` | the simulator's truth; simulated worlds only |
//! | `/aros/location` | `foxglove.LocationFix` | the estimate in WGS 84, for Foxglove's map |
//! | `/aros/scene` | `foxglove.SceneUpdate` | the orchard's trees and the path, once at the start |
//! | `/aros/log` | `foxglove.Log` | the start, each change of segment and of the controller's status, the end |
//! | `/aros/record` | `aros.TickRecord` (JSON) | every column of the 25 Hz record, flat |
//!
//! The raw record ([`aros_agent::raw_input`]), when the agent kept one, on
//! the topics a base uses, each message logged at its arrival:
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/odom` | `nav_msgs/msg/Odometry` | wheel odometry as consumed (`odom` → `base_link`) |
//! | `/imu/data` | `sensor_msgs/msg/Imu` | the IMU as consumed |
//! | `/fix` | `sensor_msgs/msg/NavSatFix` | the GNSS fix as consumed; from a GGA sentence, decoded |
//! | `/nmea_sentence` | `nmea_msgs/msg/Sentence` | the GGA sentence as it came, stamped at its time of validity |
//! | `/aros/gnss` | `foxglove.LocationFix` | the raw GNSS track, for Foxglove's map |
//! | `/battery_state` | `sensor_msgs/msg/BatteryState` | the base's battery |
//! | `/cmd_vel` | `geometry_msgs/msg/Twist` or `TwistStamped` | the command as published (instead of the record's) |
//!
//! With wheel odometry, `/tf` is the REP-105 chain `map` → `odom` (from the
//! estimate and the newest odometry pose) and `odom` → `base_link`;
//! without, `map` → `base_link`.
//!
//! Metadata records: `aros.trial` (id, kind, robot, controller, variant,
//! parameters, seed, terrain, plant, status), `aros.orchard` (name and
//! geodetic origin of the map frame) and `aros.software` (version). Log
//! times are the trial's start plus each record's time.

use aros_agent::geometry::{wrap_angle, Pose};
use aros_agent::orchard::Orchard;
use aros_agent::raw_input::{RawInput, RawMsg};
use aros_agent::record::TickRecord;
use aros_agent::ros2_msgs as msg;
use aros_agent::tracking::TrackingError;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// Foxglove's published JSON schemas (`@foxglove/schemas` 2.1.0).
pub const LOCATION_FIX_SCHEMA: &str = include_str!("foxglove/LocationFix.json");
pub const LOG_SCHEMA: &str = include_str!("foxglove/Log.json");
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("foxglove/SceneUpdate.json");

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("CDR: {0}")]
    Cdr(#[from] cdr_encoding::Error),
    #[error("no ROS 2 definition of {0}")]
    Schema(&'static str),
    #[error("the export file: {0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Load(#[from] crate::store::telemetry::LoadError),
    #[error("sample {seq}: its raw inputs are not readable: {message}")]
    Inputs { seq: i64, message: String },
}

/// What the file says about the trial besides its samples.
#[derive(Debug, Clone, Default)]
pub struct ExportInfo {
    /// `aros.trial` metadata: name → value.
    pub trial: BTreeMap<String, String>,
    /// The path's orchard (its trees for the scene, its origin for WGS 84).
    pub orchard: Option<Orchard>,
    /// The path's polyline for the scene, in `map` [m].
    pub path: Vec<(f64, f64)>,
}

/// The writer and its channels' message counters.
struct Out<W: Write + Seek> {
    w: mcap::Writer<W>,
    seq: BTreeMap<u16, u32>,
}

impl<W: Write + Seek> Out<W> {
    fn ros2(&mut self, topic: &str, ty: &'static str) -> Result<u16, ExportError> {
        let schema = aros_agent::ros2_schema::schema(ty).ok_or(ExportError::Schema(ty))?;
        let sid = self.w.add_schema(ty, "ros2msg", schema.as_bytes())?;
        Ok(self.w.add_channel(sid, topic, "cdr", &BTreeMap::new())?)
    }

    fn json(&mut self, topic: &str, name: &str, schema: &str) -> Result<u16, ExportError> {
        let sid = self.w.add_schema(name, "jsonschema", schema.as_bytes())?;
        Ok(self.w.add_channel(sid, topic, "json", &BTreeMap::new())?)
    }

    fn put(&mut self, channel: u16, ns: u64, data: &[u8]) -> Result<(), ExportError> {
        let n = self.seq.entry(channel).or_default();
        *n += 1;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: *n, log_time: ns, publish_time: ns };
        Ok(self.w.write_to_known_channel(&header, data)?)
    }

    fn cdr<T: serde::Serialize>(&mut self, channel: u16, ns: u64, m: &T) -> Result<(), ExportError> {
        let data = msg::to_cdr(m)?;
        self.put(channel, ns, &data)
    }

    fn json_msg(&mut self, channel: u16, ns: u64, v: &Value) -> Result<(), ExportError> {
        self.put(channel, ns, v.to_string().as_bytes())
    }
}

fn time(ns: u64) -> msg::Time {
    msg::Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
}

pub(crate) fn header(ns: u64, frame: &str) -> msg::Header {
    msg::Header { stamp: time(ns), frame_id: frame.into() }
}

pub(crate) fn ros_pose(p: &Pose) -> msg::Pose {
    msg::Pose { position: msg::Vector3 { x: p.x, y: p.y, z: 0.0 }, orientation: msg::Quaternion::from_yaw(p.theta) }
}

pub(crate) fn twist(v: f64, omega: f64) -> msg::Twist {
    msg::Twist { linear: msg::Vector3 { x: v, y: 0.0, z: 0.0 }, angular: msg::Vector3 { x: 0.0, y: 0.0, z: omega } }
}

pub(crate) fn odometry(ns: u64, p: &Pose, v: f64, omega: f64) -> msg::Odometry {
    msg::Odometry {
        header: header(ns, "map"),
        child_frame_id: "base_link".into(),
        pose: msg::PoseWithCovariance { pose: ros_pose(p), covariance: msg::Covariance6::default() },
        twist: msg::TwistWithCovariance { twist: twist(v, omega), covariance: msg::Covariance6::default() },
    }
}

pub(crate) fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A name as serde writes it (`small_t_turn`, `fallback_plan`).
pub(crate) fn name<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
}

pub(crate) fn log(ns: u64, level: u8, message: String) -> Value {
    json!({"timestamp": stamp(ns), "level": level, "message": message, "name": "aros", "file": "", "line": 0})
}

/// The trees as cylinders and the path as a line strip, in `map`.
pub(crate) fn scene(ns: u64, orchard: Option<&Orchard>, path: &[(f64, f64)]) -> Value {
    let identity = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let cylinders: Vec<Value> = orchard
        .map(|o| o.trees())
        .unwrap_or_default()
        .iter()
        .map(|(x, y)| {
            json!({"pose": {"position": {"x": x, "y": y, "z": 1.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                   "size": {"x": 0.3, "y": 0.3, "z": 2.0}, "bottom_scale": 1.0, "top_scale": 1.0,
                   "color": {"r": 0.18, "g": 0.45, "b": 0.2, "a": 1.0}})
        })
        .collect();
    let points: Vec<Value> = path.iter().map(|(x, y)| json!({"x": x, "y": y, "z": 0.02})).collect();
    let entity = |id: &str, cylinders: Vec<Value>, lines: Vec<Value>| {
        json!({"timestamp": stamp(ns), "frame_id": "map", "id": id, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": true,
               "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": cylinders, "lines": lines,
               "triangles": [], "texts": [], "models": []})
    };
    let path = json!({"type": 0, "pose": identity, "thickness": 0.05, "scale_invariant": false, "points": points,
                      "color": {"r": 0.14, "g": 0.37, "b": 0.61, "a": 1.0}, "colors": [], "indices": []});
    json!({"deletions": [], "entities": [entity("orchard", cylinders, vec![]), entity("path", vec![], vec![path])]})
}

/// The flat record's schema: one property per column, typed by a sample
/// cell, its unit in the description; absent values are null.
fn record_schema() -> Value {
    use aros_agent::record::{Cell, COLUMNS};
    let sample = TickRecord {
        t: 0.0,
        truth: None,
        truth_twist: None,
        estimate: Pose::default(),
        reference: Default::default(),
        command: Default::default(),
        segment: aros_agent::orchard::Segment::Straight,
        fix: 0,
        control_step: false,
        status: aros_agent::control::ControlStatus::Ok,
        solve_us: 0.0,
        iterations: 0,
        slip: None,
        reinitialised: false,
    };
    let props: serde_json::Map<String, Value> = COLUMNS
        .iter()
        .map(|c| {
            let ty = match (c.get)(&sample) {
                Cell::Num(_) | Cell::Absent => json!(["number", "null"]),
                Cell::Int(_) => json!("integer"),
                Cell::Flag(_) => json!("boolean"),
                Cell::Name(_) => json!("string"),
            };
            let unit = if c.unit.is_empty() { String::new() } else { format!(" [{}]", c.unit) };
            (c.name.to_string(), json!({"type": ty, "description": format!("{}{unit}", c.path)}))
        })
        .collect();
    json!({"title": "aros.TickRecord", "type": "object", "properties": props})
}

/// Writes a trial's samples as they come ([`Exporter::push`]) into an
/// MCAP file in the ROS 2 profile: memory holds one chunk and the
/// indexes, not the trial.
pub struct Exporter<W: Write + Seek> {
    out: Out<W>,
    start_unix: f64,
    info: ExportInfo,
    frame: aros_agent::sensors::gnss::LocalFrame,
    /// Channels by topic, added as their first message comes.
    channels: BTreeMap<&'static str, u16>,
    prev: Option<TickRecord>,
    samples: u64,
    /// The newest wheel-odometry pose (`odom` frame), for `map` → `odom`.
    odom_pose: Option<Pose>,
}

fn pose_of(p: &msg::Pose) -> Pose {
    Pose::new(p.position.x, p.position.y, p.orientation.yaw())
}

pub(crate) fn transform(ns: u64, parent: &str, child: &str, p: &Pose) -> msg::TransformStamped {
    msg::TransformStamped {
        header: header(ns, parent),
        child_frame_id: child.into(),
        transform: msg::Transform { translation: msg::Vector3 { x: p.x, y: p.y, z: 0.0 }, rotation: msg::Quaternion::from_yaw(p.theta) },
    }
}

/// `a` ∘ `b`⁻¹: the pose of `b`'s parent in `a`'s (map → odom from map →
/// base_link and odom → base_link).
fn compose_inverse(a: &Pose, b: &Pose) -> Pose {
    let th = a.theta - b.theta;
    let (c, s) = (th.cos(), th.sin());
    Pose::new(a.x - (c * b.x - s * b.y), a.y - (s * b.x + c * b.y), wrap_angle(th))
}

/// A GGA sentence's fix as `sensor_msgs/NavSatFix` (REP-145 status from
/// the GGA quality: 4 and 5 are GBAS, 2 SBAS, 1 a plain fix).
fn navsat_of_gga(ns: u64, sentence: &str, frame: &aros_agent::sensors::gnss::LocalFrame) -> Option<msg::NavSatFix> {
    let f = aros_agent::sensors::gnss::parse_gga(sentence, frame).ok()?;
    let (lat, lon) = frame.to_wgs84(f.x, f.y).ok()?;
    let status = match f.quality {
        4 | 5 => 2,
        2 => 1,
        1 => 0,
        _ => -1,
    };
    let var = f.sigma.map(|s| s * s);
    let mut cov = [0.0; 9];
    if let Some(v) = var {
        (cov[0], cov[4], cov[8]) = (v, v, 4.0 * v);
    }
    Some(msg::NavSatFix {
        header: header(ns, "gps"),
        status: msg::NavSatStatus { status, service: 1 },
        latitude: lat,
        longitude: lon,
        altitude: 0.0,
        position_covariance: cov,
        position_covariance_type: if var.is_some() { 2 } else { 0 },
    })
}

pub(crate) fn location_fix(ns: u64, frame: &str, lat: f64, lon: f64, alt: f64, cov: &[f64; 9], cov_type: u8) -> Value {
    json!({"timestamp": stamp(ns), "frame_id": frame, "latitude": lat, "longitude": lon, "altitude": alt,
           "position_covariance": cov.to_vec(), "position_covariance_type": cov_type})
}

impl<W: Write + Seek> Exporter<W> {
    /// Starts the file: metadata, and the channels every trial has.
    /// `start_unix` anchors the log times.
    pub fn new(sink: W, start_unix: f64, info: ExportInfo) -> Result<Self, ExportError> {
        let options =
            mcap::WriteOptions::new().profile("ros2").compression(Some(mcap::Compression::Zstd)).library(concat!("aros-server ", env!("CARGO_PKG_VERSION")));
        let mut out = Out { w: options.create(sink)?, seq: BTreeMap::new() };
        let meta = |name: &str, m: BTreeMap<String, String>| mcap::records::Metadata { name: name.into(), metadata: m };
        out.w.write_metadata(&meta("aros.trial", info.trial.clone()))?;
        if let Some(o) = &info.orchard {
            let g = o.origin();
            let m = BTreeMap::from([
                ("name".into(), o.name.clone()),
                ("origin_lat".into(), g.lat.to_string()),
                ("origin_lon".into(), g.lon.to_string()),
                ("frame".into(), "map: x east, y north (REP-103, REP-105), metres from the origin on the UTM grid".into()),
            ]);
            out.w.write_metadata(&meta("aros.orchard", m))?;
        }
        out.w.write_metadata(&meta("aros.software", BTreeMap::from([("aros".into(), env!("CARGO_PKG_VERSION").into())])))?;
        let frame = info.orchard.as_ref().map(Orchard::frame).unwrap_or_else(aros_agent::sensors::gnss::LocalFrame::simcoe);
        let mut e = Self { out, start_unix, info, frame, channels: BTreeMap::new(), prev: None, samples: 0, odom_pose: None };
        for (topic, ty) in [
            ("/aros/odometry", "nav_msgs/msg/Odometry"),
            ("/tf", "tf2_msgs/msg/TFMessage"),
            ("/aros/reference", "geometry_msgs/msg/PoseStamped"),
            ("/aros/tracking_error", "aros_msgs/msg/TrackingError"),
        ] {
            e.ros2_channel(topic, ty)?;
        }
        for (topic, name, schema) in [
            ("/aros/location", "foxglove.LocationFix", LOCATION_FIX_SCHEMA),
            ("/aros/scene", "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
            ("/aros/log", "foxglove.Log", LOG_SCHEMA),
        ] {
            e.json_channel(topic, name, schema)?;
        }
        let record = e.out.json("/aros/record", "aros.TickRecord", &record_schema().to_string())?;
        e.channels.insert("/aros/record", record);
        Ok(e)
    }

    fn ros2_channel(&mut self, topic: &'static str, ty: &'static str) -> Result<u16, ExportError> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let c = self.out.ros2(topic, ty)?;
        self.channels.insert(topic, c);
        Ok(c)
    }

    fn json_channel(&mut self, topic: &'static str, name: &str, schema: &str) -> Result<u16, ExportError> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let c = self.out.json(topic, name, schema)?;
        self.channels.insert(topic, c);
        Ok(c)
    }

    fn ns_of(&self, t: f64) -> u64 {
        ((self.start_unix + t) * 1e9).max(0.0) as u64
    }

    fn cdr<T: serde::Serialize>(&mut self, topic: &'static str, ty: &'static str, ns: u64, m: &T) -> Result<(), ExportError> {
        let c = self.ros2_channel(topic, ty)?;
        self.out.cdr(c, ns, m)
    }

    fn json(&mut self, topic: &'static str, ns: u64, v: &Value) -> Result<(), ExportError> {
        let c = self.channels[topic];
        self.out.json_msg(c, ns, v)
    }

    /// One raw message, logged at its arrival.
    fn raw(&mut self, i: &RawInput) -> Result<(), ExportError> {
        let ns = self.ns_of(i.arrived);
        match &i.msg {
            RawMsg::Odom(m) => {
                self.odom_pose = Some(pose_of(&m.pose.pose));
                self.cdr("/odom", "nav_msgs/msg/Odometry", ns, m)
            }
            RawMsg::Imu(m) => self.cdr("/imu/data", "sensor_msgs/msg/Imu", ns, m),
            RawMsg::Fix { fix, .. } => {
                self.cdr("/fix", "sensor_msgs/msg/NavSatFix", ns, fix)?;
                self.gnss_track(ns, fix)
            }
            RawMsg::Gga { valid_t, sentence } => {
                // Stamped at the fix's time of validity, logged at its arrival.
                let valid = self.ns_of(*valid_t);
                self.cdr("/nmea_sentence", "nmea_msgs/msg/Sentence", ns, &msg::Sentence { header: header(valid, "gps"), sentence: sentence.clone() })?;
                match navsat_of_gga(valid, sentence, &self.frame) {
                    Some(fix) => {
                        self.cdr("/fix", "sensor_msgs/msg/NavSatFix", ns, &fix)?;
                        self.gnss_track(ns, &fix)
                    }
                    None => Ok(()),
                }
            }
            RawMsg::Battery(m) => self.cdr("/battery_state", "sensor_msgs/msg/BatteryState", ns, m),
            RawMsg::CmdVel(m) => self.cdr("/cmd_vel", "geometry_msgs/msg/Twist", ns, m),
            RawMsg::CmdVelStamped(m) => self.cdr("/cmd_vel", "geometry_msgs/msg/TwistStamped", ns, m),
        }
    }

    fn gnss_track(&mut self, ns: u64, fix: &msg::NavSatFix) -> Result<(), ExportError> {
        if fix.status.status < 0 || !(fix.latitude.is_finite() && fix.longitude.is_finite()) {
            return Ok(());
        }
        self.json_channel("/aros/gnss", "foxglove.LocationFix", LOCATION_FIX_SCHEMA)?;
        let v = location_fix(ns, &fix.header.frame_id, fix.latitude, fix.longitude, fix.altitude, &fix.position_covariance, fix.position_covariance_type);
        self.json("/aros/gnss", ns, &v)
    }

    /// One 25 Hz sample and its tick's raw inputs.
    pub fn push(&mut self, r: &TickRecord, inputs: &[RawInput]) -> Result<(), ExportError> {
        let ns = self.ns_of(r.t);
        if self.prev.is_none() {
            let scene = scene(ns, self.info.orchard.as_ref(), &self.info.path);
            self.json("/aros/scene", ns, &scene)?;
            let what = self.info.trial.get("controller").map(|c| format!("trial started: {c}")).unwrap_or_else(|| "trial started".into());
            self.json("/aros/log", ns, &log(ns, 2, what))?;
        }
        for i in inputs {
            self.raw(i)?;
        }
        let p = r.estimate;
        // The estimate's twist in base_link, from the previous estimate.
        let (v, omega) = match &self.prev {
            Some(q) if r.t > q.t => {
                let dt = r.t - q.t;
                let (dx, dy) = (p.x - q.estimate.x, p.y - q.estimate.y);
                ((dx * q.estimate.theta.cos() + dy * q.estimate.theta.sin()) / dt, wrap_angle(p.theta - q.estimate.theta) / dt)
            }
            _ => (0.0, 0.0),
        };
        self.cdr("/aros/odometry", "nav_msgs/msg/Odometry", ns, &odometry(ns, &p, v, omega))?;
        let transforms = match self.odom_pose {
            Some(o) => vec![transform(ns, "map", "odom", &compose_inverse(&p, &o)), transform(ns, "odom", "base_link", &o)],
            None => vec![transform(ns, "map", "base_link", &p)],
        };
        self.cdr("/tf", "tf2_msgs/msg/TFMessage", ns, &msg::TfMessage { transforms })?;
        if inputs.is_empty() {
            // No raw record: the command as the record has it.
            self.cdr("/cmd_vel", "geometry_msgs/msg/Twist", ns, &twist(r.command.v, r.command.omega))?;
        }
        self.cdr("/aros/reference", "geometry_msgs/msg/PoseStamped", ns, &msg::PoseStamped { header: header(ns, "map"), pose: ros_pose(&r.reference.pose()) })?;
        let e = TrackingError::between(&p, &r.reference.pose());
        let te = msg::TrackingError {
            header: header(ns, "base_link"),
            x_e: e.x,
            y_e: e.y,
            theta_e: e.theta,
            v_ref: r.reference.v,
            omega_ref: r.reference.omega,
            segment: name(&r.segment),
            status: name(&r.status),
            solve_us: r.solve_us,
            control_step: r.control_step,
            iterations: r.iterations,
            fix: r.fix,
        };
        self.cdr("/aros/tracking_error", "aros_msgs/msg/TrackingError", ns, &te)?;
        if let Some(g) = r.truth {
            let tw = r.truth_twist.unwrap_or_default();
            self.cdr("/aros/ground_truth", "nav_msgs/msg/Odometry", ns, &odometry(ns, &g, tw.v, tw.omega))?;
        }
        if let Ok((lat, lon)) = self.frame.to_wgs84(p.x, p.y) {
            self.json("/aros/location", ns, &location_fix(ns, "base_link", lat, lon, 0.0, &[0.0; 9], 0))?;
        }
        if let Some(q) = self.prev {
            if q.segment != r.segment {
                self.json("/aros/log", ns, &log(ns, 2, format!("segment: {}", name(&r.segment))))?;
            }
            if q.status != r.status {
                let level = if name(&r.status) == "fallback_plan" { 3 } else { 1 };
                self.json("/aros/log", ns, &log(ns, level, format!("controller status: {}", name(&r.status))))?;
            }
        }
        self.json("/aros/record", ns, &aros_agent::record::flat_json(r))?;
        self.prev = Some(*r);
        self.samples += 1;
        Ok(())
    }

    /// Ends the file (the log's last line, the summary) and returns the sink.
    pub fn finish(mut self) -> Result<W, ExportError> {
        if let Some(last) = self.prev {
            let ns = self.ns_of(last.t);
            let status = self.info.trial.get("status").cloned().unwrap_or_default();
            let line = log(ns, 2, format!("trial ended: {status}, {} samples", self.samples));
            self.json("/aros/log", ns, &line)?;
        }
        self.out.w.finish()?;
        Ok(self.out.w.into_inner())
    }
}

/// Writes the trial's records (no raw inputs) to `sink` as an MCAP file in
/// the ROS 2 profile; the scene's path is the references' every 0.5 s
/// unless `info` has one. Returns the sink.
pub fn export<W: Write + Seek>(sink: W, records: &[TickRecord], start_unix: f64, info: &ExportInfo) -> Result<W, ExportError> {
    let mut info = info.clone();
    if info.path.is_empty() {
        info.path = records.iter().step_by(12).map(|r| (r.reference.x, r.reference.y)).collect();
    }
    let mut e = Exporter::new(sink, start_unix, info)?;
    for r in records {
        e.push(r, &[])?;
    }
    e.finish()
}

/// Exports a stored trial a page at a time into an unnamed temporary file,
/// returned at its start: memory holds a page of samples and a chunk,
/// whatever the trial's length. Runs on a blocking thread of the runtime.
pub fn export_stored(pool: &crate::store::db::Pool, trial_id: i64, start_unix: f64, info: ExportInfo) -> Result<std::fs::File, ExportError> {
    use std::io::Seek as _;
    let handle = tokio::runtime::Handle::current();
    let mut e = Exporter::new(std::io::BufWriter::with_capacity(1 << 16, tempfile::tempfile()?), start_unix, info)?;
    handle.block_on(crate::store::telemetry::for_each_page(pool, trial_id, |page| -> Result<(), ExportError> {
        for s in page {
            let inputs = s.raw_inputs().map_err(|err| ExportError::Inputs { seq: s.seq, message: err.to_string() })?;
            e.push(&s.record, &inputs)?;
        }
        Ok(())
    }))?;
    let mut file = e.finish()?.into_inner().map_err(|err| err.into_error())?;
    file.rewind()?;
    Ok(file)
}
