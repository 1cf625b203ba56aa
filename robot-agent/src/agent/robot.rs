//! The robot the agent drives: the simulated one, or a ROS 2 base through
//! the bridge. Each trial, and each standby between trials, gets a fresh
//! [`World`] from it, its clock at 0; outside trials the agent stops a real
//! base through it (e-stop while idle, shutdown).

use crate::geometry::Pose;
use crate::localizer::Localizer;
use crate::orchard::Orchard;
#[cfg(feature = "ros2")]
use crate::ros2::{Ros2Bridge, Ros2World};
use crate::standby::Standby;
use crate::trial::{sim_world_at, Estimate, SafetyStop, TrialConfig};
#[cfg(feature = "ros2")]
use crate::world::SensorFault;
use crate::world::World;
#[cfg(feature = "ros2")]
use std::sync::Arc;
use std::time::Duration;

/// How long zero twists go out when the agent exits (SIGINT/SIGTERM).
pub const SHUTDOWN_HALT: Duration = Duration::from_millis(500);

#[derive(Clone)]
pub enum Robot {
    /// The mock robot: a deterministic simulated world per trial, parked at
    /// `at` (map frame) when the agent starts, and then wherever its last
    /// trial left it.
    Sim { at: Pose },
    /// A ROS 2 base.
    #[cfg(feature = "ros2")]
    Ros2(Arc<Ros2Bridge>),
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.kind())
    }
}

impl Robot {
    /// The mock robot parked at the map's origin, which is where the
    /// default orchard's path starts.
    pub const fn sim() -> Self {
        Self::Sim { at: Pose { x: 0.0, y: 0.0, theta: 0.0 } }
    }

    /// What hello reports as the agent's motors.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Sim { .. } => "sim",
            #[cfg(feature = "ros2")]
            Self::Ros2(_) => "ros2",
        }
    }

    /// Whether an interrupted trial can be replayed to where it was (only a
    /// deterministic world can).
    pub fn resumable(&self) -> bool {
        matches!(self, Self::Sim { .. })
    }

    /// Where its battery reading comes from: the simulated pack, or the
    /// base's `/battery_state`.
    pub fn battery_source(&self, time_scale: f64) -> crate::agent::health::BatterySource {
        use crate::agent::health::BatterySource;
        match self {
            Self::Sim { .. } => BatterySource::Sim { pack: Default::default(), time_scale },
            #[cfg(feature = "ros2")]
            Self::Ros2(b) => {
                let b = b.clone();
                BatterySource::Base(Arc::new(move || b.battery()))
            }
        }
    }

    /// A world for one trial, its clock at 0; the simulated robot stands at
    /// `at` (a real one is wherever it is).
    pub fn world_at(&self, cfg: &TrialConfig, at: Pose) -> Box<dyn World> {
        match self {
            Self::Sim { .. } => Box::new(sim_world_at(cfg, at)),
            #[cfg(feature = "ros2")]
            Self::Ros2(b) => {
                let _ = at;
                Box::new(Ros2World::new(b.clone()))
            }
        }
    }

    /// The robot on standby in `orchard`'s map frame: after a trial, where
    /// it left the simulated robot (`after.0`) with the trial's localizer
    /// carried on; at the agent's start, the simulated robot at its parking
    /// pose, and a localizer that knows nothing yet.
    pub fn standby(&self, orchard: &Orchard, after: Option<(Option<Pose>, Localizer)>) -> Standby<Box<dyn World>> {
        let cfg = TrialConfig { orchard: orchard.clone(), ..Default::default() };
        let (at, loc) = match after {
            Some((at, loc)) => (at, loc),
            None => (None, Localizer::unfixed(cfg.ekf.clone(), orchard.frame(), Pose::default())),
        };
        let world: Box<dyn World> = match self {
            Self::Sim { at: parked } => {
                let mut w = sim_world_at(&cfg, at.unwrap_or(*parked));
                w.hold();
                Box::new(w)
            }
            #[cfg(feature = "ros2")]
            Self::Ros2(b) => Box::new(Ros2World::new(b.clone())),
        };
        Standby::new(world, loc, crate::teleop::Fence::around(orchard.extent(), cfg.safety.geofence_margin_m))
    }

    /// Stops the robot now, trial or not (the simulated one has no motors
    /// outside a trial).
    pub fn halt(&self) {
        #[cfg(feature = "ros2")]
        if let Self::Ros2(b) = self {
            b.halt();
        }
    }

    /// Zero twists for [`SHUTDOWN_HALT`], before the agent exits.
    pub fn shutdown(&self) {
        #[cfg(feature = "ros2")]
        if let Self::Ros2(b) = self {
            b.halt_for(SHUTDOWN_HALT);
        }
    }

    /// Why the robot stopped itself, in its own terms (a ROS 2 base's silent
    /// sensor by its topic).
    pub fn describe(&self, stop: SafetyStop) -> String {
        match (self, stop) {
            #[cfg(feature = "ros2")]
            (Self::Ros2(b), SafetyStop::Sensor(f)) => {
                let topic = match f {
                    SensorFault::OdometrySilent => &b.topics().odom,
                    SensorFault::ImuSilent => &b.topics().imu,
                };
                format!("{stop}: nothing on {topic} for longer than the sensor timeout")
            }
            _ => stop.to_string(),
        }
    }

    /// Publishes a trial's EKF estimate (for rviz and Foxglove).
    pub fn publish_estimate(&self, e: &Estimate) {
        #[cfg(feature = "ros2")]
        if let Self::Ros2(b) = self {
            b.publish_estimate(&e.pose, &e.twist, e.var_xy, e.var_yaw);
        }
        #[cfg(not(feature = "ros2"))]
        let _ = e;
    }
}
