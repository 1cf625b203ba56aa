//! State estimation: the 14 Hz EKF of Section 3.2.

pub mod ekf;

pub use ekf::{Ekf, EkfParams, GnssUpdate};
