//! The mock motors: a simulated AROS whose physics have what the
//! controllers' kinematic model leaves out (slip, skid, ICR shift, motor
//! lag, incline, uneven ground, terrain patches), and its sensors.
//!
//! * [`terrain`]: the ground: incline, unevenness, traction patches.
//! * [`plant`]: the force-based skid-steer model (Tier B truth plant).
//! * [`icr`]: the fast ICR-kinematic plant after Mandow et al. 2007 (Tier A).
//! * [`params`]: the AROS platform parameters and where each comes from.
//! * [`battery`]: the pack's charge, for health reports.
//!
//! All of it is deterministic for a given seed.

pub mod battery;
pub mod disturbance;
pub mod icr;
pub mod params;
pub mod plant;
pub mod terrain;

pub use params::PlatformParams;
pub use plant::{DynamicPlant, Plant, PlantKind, PlantState};
pub use terrain::{Terrain, TerrainKind};
