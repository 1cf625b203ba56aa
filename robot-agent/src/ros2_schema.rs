//! ROS 2 message definitions as MCAP's `ros2msg` schemas: the `.msg` text
//! of a type, then each type it uses, once, after a line of 80 `=` and
//! `MSG: pkg/Type` (the MCAP registry's ROS 2 profile, as rosbag2 writes
//! it). The definitions are ROS 2's own (`builtin_interfaces`, `std_msgs`,
//! `geometry_msgs`, `nav_msgs`, `sensor_msgs`, `tf2_msgs`, `nmea_msgs`), without their
//! comments and constants, in the field order of [`crate::ros2_msgs`];
//! AROS's own `aros_msgs/TrackingError` is [`TRACKING_ERROR`].

/// `aros_msgs/msg/TrackingError`: the tracking error of Eq. (5).
pub const TRACKING_ERROR: &str = "\
# The tracking error of Eq. (5), in the robot frame: x_e along the heading,
# y_e to its left [m], theta_e [rad]; the reference's velocities [m/s,
# rad/s]; the path's segment; the controller's status, solve time [us],
# whether it ran at this sample and its iterations; the GNSS fix quality.
std_msgs/Header header
float64 x_e
float64 y_e
float64 theta_e
float64 v_ref
float64 omega_ref
string segment
string status
float64 solve_us
bool control_step
uint32 iterations
uint8 fix";

/// Every definition, by `pkg/Type`.
const DEFS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec"),
    ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z"),
    ("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w"),
    ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation"),
    ("geometry_msgs/PoseStamped", "std_msgs/Header header\ngeometry_msgs/Pose pose"),
    ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance"),
    ("geometry_msgs/PoseWithCovarianceStamped", "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose"),
    ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular"),
    ("geometry_msgs/TwistStamped", "std_msgs/Header header\ngeometry_msgs/Twist twist"),
    ("geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance"),
    ("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation"),
    ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform"),
    ("nav_msgs/Odometry", "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"),
    (
        "sensor_msgs/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance",
    ),
    ("sensor_msgs/NavSatStatus", "int8 status\nuint16 service"),
    (
        "sensor_msgs/NavSatFix",
        "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\n\
         float64[9] position_covariance\nuint8 position_covariance_type",
    ),
    (
        "sensor_msgs/BatteryState",
        "std_msgs/Header header\nfloat32 voltage\nfloat32 temperature\nfloat32 current\nfloat32 charge\nfloat32 capacity\n\
         float32 design_capacity\nfloat32 percentage\nuint8 power_supply_status\nuint8 power_supply_health\n\
         uint8 power_supply_technology\nbool present\nfloat32[] cell_voltage\nfloat32[] cell_temperature\nstring location\nstring serial_number",
    ),
    ("tf2_msgs/TFMessage", "geometry_msgs/TransformStamped[] transforms"),
    ("nmea_msgs/Sentence", "std_msgs/Header header\nstring sentence"),
    ("aros_msgs/TrackingError", TRACKING_ERROR),
];

/// ROS 2's built-in field types: no definition of their own.
const PRIMITIVES: &[&str] =
    &["bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"];

fn definition(name: &str) -> Option<&'static str> {
    DEFS.iter().find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// The message types a definition's fields use, in field order.
fn used(def: &str) -> impl Iterator<Item = &str> {
    def.lines().filter(|l| !l.trim_start().starts_with('#')).filter_map(|l| {
        let ty = l.split_whitespace().next()?;
        let ty = ty.split('[').next().unwrap_or(ty);
        (!PRIMITIVES.contains(&ty) && !ty.starts_with("string<")).then_some(ty)
    })
}

/// The `ros2msg` schema of `name` (`pkg/msg/Type` or `pkg/Type`): its
/// definition and, depth first, each type it uses once. None for a type
/// this module does not define.
pub fn schema(name: &str) -> Option<String> {
    let name = name.replace("/msg/", "/");
    let mut out = definition(&name)?.to_string();
    let mut seen = vec![name.clone()];
    let mut todo: Vec<&str> = used(definition(&name)?).collect();
    todo.reverse();
    while let Some(ty) = todo.pop() {
        if seen.iter().any(|s| s == ty) {
            continue;
        }
        let def = definition(ty)?;
        seen.push(ty.to_string());
        out.push_str(&format!("\n{}\nMSG: {ty}\n{def}", "=".repeat(80)));
        let mut next: Vec<&str> = used(def).collect();
        next.reverse();
        todo.extend(next);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_resolves_with_each_dependency_once() {
        for (name, _) in DEFS {
            let s = schema(name).unwrap_or_else(|| panic!("{name} has an undefined dependency"));
            let deps: Vec<&str> = s.lines().filter_map(|l| l.strip_prefix("MSG: ")).collect();
            let mut unique = deps.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(deps.len(), unique.len(), "{name}: {deps:?}");
            assert!(!deps.contains(name), "{name} lists itself");
        }
        let odom = schema("nav_msgs/msg/Odometry").unwrap();
        assert!(odom.starts_with("std_msgs/Header header\nstring child_frame_id\n"));
        for dep in ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance", "geometry_msgs/Point", "geometry_msgs/Vector3"] {
            assert!(odom.contains(&format!("\n{}\nMSG: {dep}\n", "=".repeat(80))), "{dep} in {odom}");
        }
        assert_eq!(schema("nav_msgs/msg/Nothing"), None);
    }

    #[test]
    fn cdr_matches_the_wire_layout_of_a_known_message() {
        use crate::ros2_msgs::{from_cdr, to_cdr, Header, Time, Twist, TwistStamped, Vector3};
        // A Twist is six little-endian float64s after the encapsulation header.
        let t = Twist { linear: Vector3 { x: 0.5, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: -0.25 } };
        let b = to_cdr(&t).unwrap();
        assert_eq!(b.len(), 4 + 48);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..12], &0.5f64.to_le_bytes());
        assert_eq!(&b[44..52], &(-0.25f64).to_le_bytes());
        assert_eq!(from_cdr::<Twist>(&b).unwrap(), t);
        // A stamped one: sec, nanosec, the frame id's length (with its NUL),
        // its bytes and NUL, padding to 8 before the first float64.
        let s = TwistStamped { header: Header { stamp: Time { sec: 7, nanosec: 9 }, frame_id: "base_link".into() }, twist: t };
        let b = to_cdr(&s).unwrap();
        assert_eq!(&b[4..8], &7i32.to_le_bytes());
        assert_eq!(&b[8..12], &9u32.to_le_bytes());
        assert_eq!(&b[12..16], &10u32.to_le_bytes());
        assert_eq!(&b[16..26], b"base_link\0");
        assert_eq!(b.len(), 4 + 24 + 48, "22 bytes padded to 24, then six float64s");
        assert_eq!(from_cdr::<TwistStamped>(&b).unwrap(), s);
        assert!(from_cdr::<Twist>(&[0, 0, 0, 0, 1]).is_err(), "big-endian or garbage is refused");
    }
}
