//! Motion models used by the controllers. The controllers all design against
//! the kinematic unicycle of Eq. (3); the plant that *violates* it lives in
//! the simulator.

pub mod unicycle;

pub use unicycle::{rk4_step, rk4_step_with_jacobians, unicycle_rate, StepJacobians};
