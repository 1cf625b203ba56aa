//! The ROS 2 side of the agent, spoken natively over DDS in pure Rust
//! (`ros2-client` on RustDDS; no ROS installation), with ROS 2's DDS names
//! (`rt/` topics, `pkg::msg::dds_::Type_` types, CDR), so `ros2 topic echo`
//! and rmw_cyclonedds / rmw_fastrtps peers see the topics.
//!
//! * [`msgs`]: the messages, in `.msg` field order ([`crate::ros2_msgs`],
//!   compiled without the DDS stack too: the server writes them to MCAP).
//! * [`topics`]: the interface's topic names, remappable.
//! * [`convert`]: messages ↔ the loop's measurements (REP-103, REP-145;
//!   [`crate::ros2_convert`], compiled without the DDS stack: a record's
//!   raw inputs are replayed through it).
//! * [`bridge`]: the long-lived node: `/cmd_vel` out, `/odom`, `/imu/data`
//!   and `/fix` (or NMEA straight from the receiver) in, and the EKF
//!   estimate ([`OdometryPublisher`], `/aros/odometry`, `map` → `base_link`).
//! * [`world`]: the bridge as one trial's `World`.

pub mod bridge;
pub use crate::ros2_convert as convert;
pub use crate::ros2_msgs as msgs;
pub mod topics;
pub mod world;

pub use bridge::{BridgeConfig, GnssFeed, Ros2Bridge};
pub use topics::Topics;
pub use world::Ros2World;

use crate::geometry::{Pose, Twist};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile, Subscription};

/// Why the ROS 2 side could not start.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("cannot join ROS 2 domain {domain}: {message}")]
    Domain { domain: u16, message: String },
    #[error("topic `{topic}`: {message}")]
    Topic { topic: String, message: String },
}

/// The DDS type name of a ROS 2 message, e.g. `geometry_msgs::msg::dds_::Twist_`.
pub fn type_name(package: &str, message: &str) -> String {
    format!("{package}::msg::dds_::{message}_")
}

/// The highest domain whose RTPS ports (7400 + 250·d + …) stay below
/// Linux's ephemeral port range (32768–60999). Domains up to 232 are valid,
/// but above this one another process's ephemeral socket may hold the port
/// a participant needs; ROS 2's domain-ID guide gives the same bound.
pub const SAFE_DOMAIN_MAX: u16 = 101;

/// `ROS_DOMAIN_ID` from the environment (0 when unset or not a number
/// from 0 to 232, as ROS 2 does).
pub fn domain_from_env() -> u16 {
    std::env::var("ROS_DOMAIN_ID").ok().and_then(|d| d.trim().parse::<u16>().ok()).filter(|d| *d <= 232).unwrap_or(0)
}

/// A ROS 2 node of the agent, its spinner running on its own thread.
pub struct Ros2Node {
    node: ros2_client::Node,
    _spinner: std::thread::JoinHandle<()>,
}

impl Ros2Node {
    pub fn new(domain: u16, name: &str) -> Result<Self, Ros2Error> {
        let err = |e: &dyn std::fmt::Display| Ros2Error::Domain { domain, message: e.to_string() };
        let context = Context::with_options(ContextOptions::new().domain_id(domain)).map_err(|e| err(&e))?;
        let mut node = context.new_node(NodeName::new("/", name).map_err(|e| err(&format!("{e:?}")))?, NodeOptions::new()).map_err(|e| err(&e))?;
        let spinner = node.spinner().map_err(|e| err(&e))?;
        let spin = std::thread::Builder::new()
            .name("aros-ros2".into())
            .spawn(move || {
                if let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() {
                    let _ = rt.block_on(spinner.spin());
                }
            })
            .map_err(|e| err(&e))?;
        Ok(Self { node, _spinner: spin })
    }

    /// A publisher of `T` on `topic` (a ROS name such as `/aros/odometry`).
    pub fn publisher<T: serde::Serialize>(&mut self, topic: &str, package: &str, message: &str, qos: &QosProfile) -> Result<Publisher<T>, Ros2Error> {
        let terr = |m: String| Ros2Error::Topic { topic: topic.to_string(), message: m };
        let (ns, base) = split_name(topic);
        let name = Name::new(ns, base).map_err(|e| terr(format!("{e:?}")))?;
        let t = self.node.create_topic(&name, MessageTypeName::new(package, message), qos).map_err(|e| terr(e.to_string()))?;
        self.node.create_publisher::<T>(&t, Some(qos.clone())).map_err(|e| terr(e.to_string()))
    }

    /// A subscription of `T` on `topic`.
    pub fn subscription<T: serde::de::DeserializeOwned + 'static>(
        &mut self,
        topic: &str,
        package: &str,
        message: &str,
        qos: &QosProfile,
    ) -> Result<Subscription<T>, Ros2Error> {
        let terr = |m: String| Ros2Error::Topic { topic: topic.to_string(), message: m };
        let (ns, base) = split_name(topic);
        let name = Name::new(ns, base).map_err(|e| terr(format!("{e:?}")))?;
        let t = self.node.create_topic(&name, MessageTypeName::new(package, message), qos).map_err(|e| terr(e.to_string()))?;
        self.node.create_subscription::<T>(&t, Some(qos.clone())).map_err(|e| terr(e.to_string()))
    }
}

/// `/a/b/c` → (`/a/b`, `c`); `/c` → (`/`, `c`).
fn split_name(topic: &str) -> (&str, &str) {
    match topic.rsplit_once('/') {
        Some(("", base)) => ("/", base),
        Some((ns, base)) => (ns, base),
        None => ("/", topic),
    }
}

/// Publishes the agent's EKF estimate as `nav_msgs/Odometry` in `map`.
pub struct OdometryPublisher {
    publisher: Publisher<msgs::Odometry>,
    topic: String,
}

impl OdometryPublisher {
    /// The default topic, `/aros/odometry`, reliable.
    pub fn new(node: &mut Ros2Node, topic: &str) -> Result<Self, Ros2Error> {
        Ok(Self { publisher: node.publisher(topic, "nav_msgs", "Odometry", &QosProfile::publisher_default())?, topic: topic.to_string() })
    }

    /// Publishes `pose` (map frame) and `twist` (base_link) at time `stamp` [UNIX s],
    /// with the position and yaw variances on their diagonals.
    pub fn publish(&self, stamp: f64, pose: &Pose, twist: &Twist, var_xy: f64, var_yaw: f64) -> Result<(), Ros2Error> {
        let mut pc = [0.0; 36];
        (pc[0], pc[7], pc[35]) = (var_xy, var_xy, var_yaw);
        // z, roll and pitch are not estimated (planar robot): a large variance.
        (pc[14], pc[21], pc[28]) = (1e6, 1e6, 1e6);
        let m = msgs::Odometry {
            header: msgs::Header { stamp: msgs::Time::from_secs(stamp), frame_id: "map".into() },
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose { position: msgs::Vector3 { x: pose.x, y: pose.y, z: 0.0 }, orientation: msgs::Quaternion::from_yaw(pose.theta) },
                covariance: msgs::Covariance6(pc),
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist {
                    linear: msgs::Vector3 { x: twist.v, ..Default::default() },
                    angular: msgs::Vector3 { z: twist.omega, ..Default::default() },
                },
                covariance: msgs::Covariance6::default(),
            },
        };
        self.publisher.publish(m).map_err(|e| Ros2Error::Topic { topic: self.topic.clone(), message: format!("{e:?}") })
    }
}
