#!/usr/bin/env python3
"""An independent reader of AROS's MCAP exports, for the tests: PyPI's
`mcap` reads the file (its summary, indexes and zstd chunks),
`mcap-ros2-support` decodes every `cdr` message by the `ros2msg` schema in
the file (not by AROS's code), and `jsonschema` validates every `json`
message against the JSON schema in the file. The Foxglove schemas in the
file are compared with FOXGLOVE_DIR's (the ones Foxglove publishes,
exported from @foxglove/schemas by the test).

    python3 scripts/mcap_check.py FILE [FOXGLOVE_DIR]

prints one JSON object: the profile, the metadata, and per topic its
schema, encoding, message count, first and last log time [ns] and its first
message decoded (field names and values; NaN as null); exits 1 with the reason on any
message that does not decode or validate.

    python3 scripts/mcap_check.py write-bag OUT

writes, with mcap-ros2-support's writer (not AROS's), a bag a
third-party robot could have recorded: `/pose` (geometry_msgs/msg/
PoseStamped) at 25 Hz for 10 s from t = 1.7e9 s, x = 0.5 t, y = 0.1 m,
yaw 0.05 rad, and `/cmd_vel` (geometry_msgs/msg/Twist) at 25 Hz with
v = 0.6 m/s, omega = 0; the test computes its metrics by hand.
"""
import json
import sys
import types

import jsonschema
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(m, depth=0):
    """A decoded ROS 2 message as JSON-able data."""
    if depth > 8:
        return "…"
    if isinstance(m, types.SimpleNamespace):
        # mcap-ros2-support's messages keep their fields in __slots__.
        fields = getattr(m, "__slots__", None) or list(vars(m))
        return {k: plain(getattr(m, k), depth + 1) for k in fields}
    if isinstance(m, (list, tuple)):
        return [plain(x, depth + 1) for x in m]
    if isinstance(m, bytes):
        return list(m)
    if isinstance(m, float) and m != m:
        return None  # NaN (a BatteryState's unknowns): JSON has no NaN
    return m


def main(path, foxglove_dir=None):
    out = {"topics": {}}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        out["profile"] = header.profile
        summary = reader.get_summary()
        out["chunks"] = len(summary.chunk_indexes)
        out["compression"] = sorted({c.compression for c in summary.chunk_indexes})
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        validators = {}
        for schema, channel, message in reader.iter_messages():
            t = out["topics"].setdefault(
                channel.topic,
                {"schema": schema.name, "schema_encoding": schema.encoding, "encoding": channel.message_encoding, "count": 0},
            )
            if channel.message_encoding == "cdr":
                dec = validators.get(channel.id) or DecoderFactory().decoder_for("cdr", schema)
                validators[channel.id] = dec
                decoded = plain(dec(message.data))
            elif channel.message_encoding == "json":
                v = validators.get(channel.id)
                if v is None:
                    v = jsonschema.Draft7Validator(json.loads(schema.data))
                    validators[channel.id] = v
                decoded = json.loads(message.data)
                errors = sorted(v.iter_errors(decoded), key=str)
                if errors:
                    print(f"{channel.topic} message {t['count']}: {errors[0].message}", file=sys.stderr)
                    sys.exit(1)
            else:
                print(f"{channel.topic}: unexpected encoding {channel.message_encoding}", file=sys.stderr)
                sys.exit(1)
            if t["count"] == 0:
                t["first"] = decoded
                t["first_ns"] = message.log_time
            t["count"] += 1
            t["last_ns"] = message.log_time
        if foxglove_dir:
            for s in summary.schemas.values():
                if s.name.startswith("foxglove."):
                    published = json.load(open(f"{foxglove_dir}/{s.name.split('.', 1)[1]}.json"))
                    if json.loads(s.data) != published:
                        print(f"{s.name}: the file's schema is not Foxglove's published one", file=sys.stderr)
                        sys.exit(1)
    print(json.dumps(out))


SEP = "=" * 80
POSE_STAMPED = "\n".join([
    "std_msgs/Header header",
    "geometry_msgs/Pose pose",
    SEP, "MSG: std_msgs/Header", "builtin_interfaces/Time stamp", "string frame_id",
    SEP, "MSG: builtin_interfaces/Time", "int32 sec", "uint32 nanosec",
    SEP, "MSG: geometry_msgs/Pose", "Point position", "Quaternion orientation",
    SEP, "MSG: geometry_msgs/Point", "float64 x", "float64 y", "float64 z",
    SEP, "MSG: geometry_msgs/Quaternion", "float64 x 0", "float64 y 0", "float64 z 0", "float64 w 1",
])
TWIST = "\n".join([
    "Vector3 linear", "Vector3 angular",
    SEP, "MSG: geometry_msgs/Vector3", "float64 x", "float64 y", "float64 z",
])


def write_bag(out):
    import math

    from mcap_ros2.writer import Writer

    t0 = 1_700_000_000 * 10**9
    with open(out, "wb") as f:
        w = Writer(f)
        pose = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED)
        twist = w.register_msgdef("geometry_msgs/msg/Twist", TWIST)
        for k in range(251):
            ns = t0 + k * 40_000_000
            t = k * 0.04
            stamp = {"sec": ns // 10**9, "nanosec": ns % 10**9}
            q = {"x": 0.0, "y": 0.0, "z": math.sin(0.025), "w": math.cos(0.025)}
            w.write_message("/pose", pose, {"header": {"stamp": stamp, "frame_id": "map"}, "pose": {"position": {"x": 0.5 * t, "y": 0.1, "z": 0.0}, "orientation": q}}, log_time=ns, publish_time=ns, sequence=k)
            w.write_message("/cmd_vel", twist, {"linear": {"x": 0.6, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}, log_time=ns, publish_time=ns, sequence=k)
        w.finish()


if __name__ == "__main__":
    if sys.argv[1] == "write-bag":
        write_bag(sys.argv[2])
    else:
        main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
