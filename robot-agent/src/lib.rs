//! AROS onboard agent library.
//!
//! The functional core of the Autonomous Robot for Orchard Surveying:
//! geometry and heading conventions ([`geometry`]), the kinematic model of
//! Eq. (3) ([`model`]), reference windows ([`reference`]), the tracking error
//! of Eqs. (5)–(6) ([`tracking`]), the sliding surfaces of Eq. (20)
//! ([`sliding`]), the six controllers ([`control`]) and the NMPC's optimal
//! control problem and SQP solver on Clarabel ([`ocp`]). Everything here is
//! pure and deterministic; clocks, sockets and files live in the binary.

pub mod agent;
pub mod cli;
pub mod closed_loop;
pub mod control;
pub mod estimation;
pub mod geometry;
pub mod link;
pub mod metrics;
pub mod model;
pub mod motors;
pub mod names;
pub mod ocp;
pub mod orchard;
pub mod record;
pub mod reference;
pub mod ros2;
pub mod sensors;
pub mod sim;
pub mod sliding;
pub mod tracking;
pub mod trajectories;
pub mod trial;
pub mod world;
