//! The onboard agent: the imperative shell that runs trials against the
//! motors on the robot's clock and talks to the server.
//!
//! * [`spool`]: the durable telemetry spool (nothing is lost).
//! * [`onboard`]: the control loop thread: trials, e-stop, safety.
//! * [`runtime`]: the WebSocket link with reconnects.
//! * [`gnss_input`]: NMEA straight from an RTK receiver over TCP (for real robots).

pub mod gnss_input;
pub mod onboard;
pub mod runtime;
pub mod spool;

pub use runtime::{run_agent, AgentConfig};
