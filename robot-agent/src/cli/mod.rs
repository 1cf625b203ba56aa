//! The `aros-agent` sub-commands' pure parts: request parsing, solving and
//! response formatting. `main.rs` only wires them to stdin/stdout.

pub mod compare;
pub mod config_file;
pub mod credentials;
pub mod demo;
pub mod metrics;
pub mod ocp;
pub mod output;
pub mod reestimate;
pub mod run;
