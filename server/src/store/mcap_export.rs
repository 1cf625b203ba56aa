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
//! Metadata records: `aros.trial` (id, kind, robot, controller, variant,
//! parameters, seed, terrain, plant, status), `aros.orchard` (name and
//! geodetic origin of the map frame) and `aros.software` (version). Log
//! times are the trial's start plus each record's time.

use aros_agent::geometry::{wrap_angle, Pose};
use aros_agent::orchard::Orchard;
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
}

/// What the file says about the trial besides its samples.
#[derive(Debug, Clone, Default)]
pub struct ExportInfo {
    /// `aros.trial` metadata: name → value.
    pub trial: BTreeMap<String, String>,
    /// The path's orchard (its trees for the scene, its origin for WGS 84).
    pub orchard: Option<Orchard>,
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

fn header(ns: u64, frame: &str) -> msg::Header {
    msg::Header { stamp: time(ns), frame_id: frame.into() }
}

fn ros_pose(p: &Pose) -> msg::Pose {
    msg::Pose { position: msg::Vector3 { x: p.x, y: p.y, z: 0.0 }, orientation: msg::Quaternion::from_yaw(p.theta) }
}

fn twist(v: f64, omega: f64) -> msg::Twist {
    msg::Twist { linear: msg::Vector3 { x: v, y: 0.0, z: 0.0 }, angular: msg::Vector3 { x: 0.0, y: 0.0, z: omega } }
}

fn odometry(ns: u64, p: &Pose, v: f64, omega: f64) -> msg::Odometry {
    msg::Odometry {
        header: header(ns, "map"),
        child_frame_id: "base_link".into(),
        pose: msg::PoseWithCovariance { pose: ros_pose(p), covariance: msg::Covariance6::default() },
        twist: msg::TwistWithCovariance { twist: twist(v, omega), covariance: msg::Covariance6::default() },
    }
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A name as serde writes it (`small_t_turn`, `fallback_plan`).
fn name<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
}

fn log(ns: u64, level: u8, message: String) -> Value {
    json!({"timestamp": stamp(ns), "level": level, "message": message, "name": "aros", "file": "", "line": 0})
}

/// The trees as cylinders and the path (the references, every 0.5 s) as a
/// line strip, in `map`.
fn scene(ns: u64, orchard: Option<&Orchard>, records: &[TickRecord]) -> Value {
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
    let points: Vec<Value> = records.iter().step_by(12).map(|r| json!({"x": r.reference.x, "y": r.reference.y, "z": 0.02})).collect();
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

/// Writes the trial's records to `sink` as an MCAP file in the ROS 2
/// profile; `start_unix` anchors the log times. Returns the sink.
pub fn export<W: Write + Seek>(sink: W, records: &[TickRecord], start_unix: f64, info: &ExportInfo) -> Result<W, ExportError> {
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

    let odom = out.ros2("/aros/odometry", "nav_msgs/msg/Odometry")?;
    let tf = out.ros2("/tf", "tf2_msgs/msg/TFMessage")?;
    let cmd = out.ros2("/cmd_vel", "geometry_msgs/msg/Twist")?;
    let reference = out.ros2("/aros/reference", "geometry_msgs/msg/PoseStamped")?;
    let error = out.ros2("/aros/tracking_error", "aros_msgs/msg/TrackingError")?;
    let truth = if records.iter().any(|r| r.truth.is_some()) { Some(out.ros2("/aros/ground_truth", "nav_msgs/msg/Odometry")?) } else { None };
    let location = out.json("/aros/location", "foxglove.LocationFix", LOCATION_FIX_SCHEMA)?;
    let scene_ch = out.json("/aros/scene", "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA)?;
    let log_ch = out.json("/aros/log", "foxglove.Log", LOG_SCHEMA)?;
    let record = out.json("/aros/record", "aros.TickRecord", &record_schema().to_string())?;
    let frame = info.orchard.as_ref().map(Orchard::frame).unwrap_or_else(aros_agent::sensors::gnss::LocalFrame::simcoe);

    let ns_of = |t: f64| ((start_unix + t) * 1e9).max(0.0) as u64;
    if let Some(first) = records.first() {
        let ns = ns_of(first.t);
        out.json_msg(scene_ch, ns, &scene(ns, info.orchard.as_ref(), records))?;
        let what = info.trial.get("controller").map(|c| format!("trial started: {c}")).unwrap_or_else(|| "trial started".into());
        out.json_msg(log_ch, ns, &log(ns, 2, what))?;
    }
    let mut prev: Option<&TickRecord> = None;
    for r in records {
        let ns = ns_of(r.t);
        let p = &r.estimate;
        // The estimate's twist in base_link, from the previous estimate.
        let (v, omega) = match prev {
            Some(q) if r.t > q.t => {
                let dt = r.t - q.t;
                let (dx, dy) = (p.x - q.estimate.x, p.y - q.estimate.y);
                ((dx * q.estimate.theta.cos() + dy * q.estimate.theta.sin()) / dt, wrap_angle(p.theta - q.estimate.theta) / dt)
            }
            _ => (0.0, 0.0),
        };
        out.cdr(odom, ns, &odometry(ns, p, v, omega))?;
        let t = msg::TransformStamped {
            header: header(ns, "map"),
            child_frame_id: "base_link".into(),
            transform: msg::Transform { translation: msg::Vector3 { x: p.x, y: p.y, z: 0.0 }, rotation: msg::Quaternion::from_yaw(p.theta) },
        };
        out.cdr(tf, ns, &msg::TfMessage { transforms: vec![t] })?;
        out.cdr(cmd, ns, &twist(r.command.v, r.command.omega))?;
        out.cdr(reference, ns, &msg::PoseStamped { header: header(ns, "map"), pose: ros_pose(&r.reference.pose()) })?;
        let e = TrackingError::between(p, &r.reference.pose());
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
        out.cdr(error, ns, &te)?;
        if let (Some(ch), Some(g)) = (truth, r.truth) {
            let tw = r.truth_twist.unwrap_or_default();
            out.cdr(ch, ns, &odometry(ns, &g, tw.v, tw.omega))?;
        }
        if let Ok((lat, lon)) = frame.to_wgs84(p.x, p.y) {
            let fix = json!({"timestamp": stamp(ns), "frame_id": "base_link", "latitude": lat, "longitude": lon, "altitude": 0.0,
                             "position_covariance": (vec![0.0f64; 9]), "position_covariance_type": 0});
            out.json_msg(location, ns, &fix)?;
        }
        if let Some(q) = prev {
            if q.segment != r.segment {
                out.json_msg(log_ch, ns, &log(ns, 2, format!("segment: {}", name(&r.segment))))?;
            }
            if q.status != r.status {
                let level = if name(&r.status) == "fallback_plan" { 3 } else { 1 };
                out.json_msg(log_ch, ns, &log(ns, level, format!("controller status: {}", name(&r.status))))?;
            }
        }
        out.json_msg(record, ns, &aros_agent::record::flat_json(r))?;
        prev = Some(r);
    }
    if let Some(last) = records.last() {
        let ns = ns_of(last.t);
        let status = info.trial.get("status").cloned().unwrap_or_default();
        out.json_msg(log_ch, ns, &log(ns, 2, format!("trial ended: {status}, {} samples", records.len())))?;
    }
    out.w.finish()?;
    Ok(out.w.into_inner())
}
