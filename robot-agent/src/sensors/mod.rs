//! The robot's sensors, simulated in their own output formats, and the
//! agent-side decoding that would run unchanged on the robot.
//!
//! * [`encoder`]: wheel encoder counts → wheel odometry (rim speed, not ground speed).
//! * [`imu`]: a UM7-like yaw and yaw-rate sensor with noise, bias random walk, quantisation.
//! * [`gnss`]: an RTK receiver emitting NMEA 0183 GGA at 5 Hz with a fix-quality
//!   Markov chain; the agent parses it with the `nmea` crate and projects to
//!   the local `map` frame through UTM (`utm` crate).
//! * [`nmea_stream`]: a real receiver's NMEA byte stream (`nmea+tcp://`,
//!   `nmea+serial://`) split into checked GGA sentences for the same path.
//! * [`gnss_input`]: the thread that reads that stream from the receiver,
//!   reconnecting (the one piece here that touches a device).

pub mod encoder;
pub mod gnss;
#[cfg(feature = "ros2")]
pub mod gnss_input;
pub mod imu;
pub mod nmea_stream;
