//! The onboard agent: the imperative shell that runs trials against the
//! motors on the robot's clock and talks to the server.
//!
//! * [`spool`]: the durable telemetry spool (nothing is lost).
//! * [`health`]: the health probe (computer, spool, link, battery).
//! * [`onboard`]: the control loop thread: trials, e-stop, safety.
//! * [`runtime`]: the WebSocket link with reconnects.
//! * [`robot`]: the robot the agent drives: simulated, or a ROS 2 base.
//! * [`tls`]: how the link is secured (WSS, CAs, no cleartext token).
//! * [`watchdog`]: systemd's `READY=1` and `WATCHDOG=1` notifications.

pub mod health;
pub mod onboard;
pub mod robot;
pub mod runtime;
pub mod spool;
pub mod tls;
pub mod watchdog;

pub use runtime::{run_agent, AgentConfig};
