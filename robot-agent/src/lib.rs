//! AROS onboard agent library.
//!
//! The functional core of the Autonomous Robot for Orchard Surveying:
//! geometry and heading conventions ([`geometry`]), the kinematic model of
//! Eq. (3) ([`model`]), reference windows ([`reference`]), the tracking error
//! of Eqs. (5)–(6) ([`tracking`]), the sliding surfaces of Eq. (20)
//! ([`sliding`]), the six controllers ([`control`]) and the NMPC's optimal
//! control problem and SQP solver on Clarabel ([`ocp`]), the EKF
//! ([`estimation`]), the mock motors ([`sim`]), paths ([`orchard`]), the
//! onboard loop ([`trial`]) and the paper's metrics ([`metrics`]): pure,
//! deterministic code over plain data, which runs on the robot, in the
//! simulator and in the server alike.
//!
//! The I/O lives in modules of its own at the edge: the agent's link
//! runtime, spool and onboard thread ([`agent`]), the ROS 2 bridge
//! (`ros2`, feature `ros2`), the real receiver's NMEA input
//! (`sensors::gnss_input`, feature `ros2`), the command line's parts (`cli`,
//! feature `cli`) and [`logging`]. The server builds this crate without
//! `ros2` and `cli`, so it compiles no DDS stack.

pub mod agent;
pub mod approach;
pub mod bag;
pub mod bag_records;
#[cfg(feature = "cli")]
pub mod cli;
pub mod closed_loop;
pub mod control;
pub mod estimation;
pub mod geometry;
pub mod health;
pub mod link;
pub mod localizer;
pub mod logging;
pub mod metrics;
pub mod model;
pub mod motors;
pub mod names;
pub mod ocp;
pub mod orchard;
pub mod raw_input;
pub mod readiness;
pub mod record;
pub mod reeds_shepp;
pub mod reestimate;
pub mod reference;
pub mod robot_settings;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod ros2_convert;
pub mod ros2_msgs;
pub mod ros2_schema;
pub mod sensors;
pub mod sim;
pub mod sliding;
pub mod standby;
pub mod teleop;
pub mod tracking;
pub mod trajectories;
pub mod trial;
pub mod world;
