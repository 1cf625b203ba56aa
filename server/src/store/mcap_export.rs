//! MCAP export of a trial's telemetry, for Foxglove: JSON-encoded messages
//! on JSON-schema channels. Poses use Foxglove's `foxglove.PoseInFrame`
//! layout (frame `map`, REP-105), commands `geometry_msgs/Twist`'s.
//!
//! | topic | content |
//! |---|---|
//! | `/aros/pose` | EKF estimate (PoseInFrame) |
//! | `/aros/ground_truth` | simulator truth (PoseInFrame); simulated worlds only |
//! | `/aros/reference` | reference pose (PoseInFrame) |
//! | `/aros/cmd_vel` | command (Twist) with the reference velocities |
//! | `/aros/tracking_error` | x_e, y_e, θ_e of Eq. (5), segment, solver time |
//! | `/aros/gnss_fix` | GGA fix quality |
//! | `/aros/record` | every column of the record, flat (`aros_agent::record::COLUMNS`), each with its unit in the schema |

use aros_agent::geometry::Pose;
use aros_agent::record::TickRecord;
use aros_agent::tracking::TrackingError;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Cursor;

fn pose_schema() -> Value {
    json!({"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {
            "position": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
            "orientation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}}}}})
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn pose_msg(ns: u64, p: &Pose) -> Value {
    let (s, c) = (0.5 * p.theta).sin_cos();
    json!({"timestamp": stamp(ns), "frame_id": "map", "pose": {"position": {"x": p.x, "y": p.y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}}})
}

/// The flat record's schema: one property per column, typed by a sample
/// cell, its unit in the description; absent values are null.
fn record_schema() -> Value {
    use aros_agent::record::{Cell, COLUMNS};
    let sample = aros_agent::record::TickRecord {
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

/// Writes the telemetry as an MCAP file. `start_unix` anchors log times.
pub fn export(records: &[TickRecord], start_unix: f64) -> Result<Vec<u8>, mcap::McapError> {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new()))?;
    let meta = BTreeMap::new();
    let channel = |w: &mut mcap::Writer<Cursor<Vec<u8>>>, topic: &str, name: &str, schema: Value| -> Result<u16, mcap::McapError> {
        let sid = w.add_schema(name, "jsonschema", schema.to_string().as_bytes())?;
        w.add_channel(sid, topic, "json", &meta)
    };
    let pose = channel(&mut w, "/aros/pose", "foxglove.PoseInFrame", pose_schema())?;
    let truth = channel(&mut w, "/aros/ground_truth", "foxglove.PoseInFrame", pose_schema())?;
    let reference = channel(&mut w, "/aros/reference", "foxglove.PoseInFrame", pose_schema())?;
    let num = json!({"type": "number"});
    let vec3 = json!({"type": "object", "properties": {"x": num, "y": num, "z": num}});
    let cmd = channel(
        &mut w,
        "/aros/cmd_vel",
        "aros.CommandTwist",
        json!({"type": "object", "properties": {"linear": vec3, "angular": vec3, "reference_v": num, "reference_omega": num}}),
    )?;
    let err = channel(
        &mut w,
        "/aros/tracking_error",
        "aros.TrackingError",
        json!({"type": "object", "properties": {"x_e": num, "y_e": num, "theta_e": num, "segment": {"type": "string"}, "solve_us": num, "status": {"type": "string"}}}),
    )?;
    let fix = channel(&mut w, "/aros/gnss_fix", "aros.GnssFix", json!({"type": "object", "properties": {"quality": {"type": "integer"}}}))?;
    let record = channel(&mut w, "/aros/record", "aros.TickRecord", record_schema())?;
    for (i, r) in records.iter().enumerate() {
        let ns = ((start_unix + r.t) * 1e9).max(0.0) as u64;
        // Against the estimate, as the paper's Fig. 7 and the series endpoint.
        let te = TrackingError::between(&r.estimate, &r.reference.pose());
        let msgs = [
            (pose, Some(pose_msg(ns, &r.estimate))),
            // Ground truth exists in simulated worlds only.
            (truth, r.truth.map(|p| pose_msg(ns, &p))),
            (reference, Some(pose_msg(ns, &r.reference.pose()))),
            (
                cmd,
                Some(
                    json!({"linear": {"x": r.command.v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": r.command.omega}, "reference_v": r.reference.v, "reference_omega": r.reference.omega}),
                ),
            ),
            (err, Some(json!({"x_e": te.x, "y_e": te.y, "theta_e": te.theta, "segment": r.segment, "solve_us": r.solve_us, "status": r.status}))),
            (fix, Some(json!({"quality": r.fix}))),
            (record, Some(aros_agent::record::flat_json(r))),
        ];
        for (ch, m) in msgs.into_iter().filter_map(|(ch, m)| m.map(|m| (ch, m))) {
            let header = mcap::records::MessageHeader { channel_id: ch, sequence: i as u32, log_time: ns, publish_time: ns };
            w.write_to_known_channel(&header, m.to_string().as_bytes())?;
        }
    }
    w.finish()?;
    Ok(w.into_inner().into_inner())
}
