//! The robot the agent drives: the simulated one, or a ROS 2 base through
//! the bridge. Each trial gets a fresh [`World`] from it; outside trials
//! the agent stops a real base through it (e-stop while idle, shutdown).

use crate::orchard::Path;
#[cfg(feature = "ros2")]
use crate::ros2::{Ros2Bridge, Ros2World};
use crate::trial::{sim_world, Estimate, SafetyStop, TrialConfig};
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
    /// The mock robot: a deterministic simulated world per trial.
    Sim,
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
    /// What hello reports as the agent's motors.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            #[cfg(feature = "ros2")]
            Self::Ros2(_) => "ros2",
        }
    }

    /// Whether an interrupted trial can be replayed to where it was (only a
    /// deterministic world can).
    pub fn resumable(&self) -> bool {
        matches!(self, Self::Sim)
    }

    /// Where its battery reading comes from: the simulated pack, or the
    /// base's `/battery_state`.
    pub fn battery_source(&self, time_scale: f64) -> crate::agent::health::BatterySource {
        use crate::agent::health::BatterySource;
        match self {
            Self::Sim => BatterySource::Sim { pack: Default::default(), time_scale },
            #[cfg(feature = "ros2")]
            Self::Ros2(b) => {
                let b = b.clone();
                BatterySource::Base(Arc::new(move || b.battery()))
            }
        }
    }

    /// A world for one trial, its clock at 0.
    pub fn world(&self, cfg: &TrialConfig, path: &Path) -> Box<dyn World> {
        match self {
            Self::Sim => Box::new(sim_world(cfg, path)),
            #[cfg(feature = "ros2")]
            Self::Ros2(b) => Box::new(Ros2World::new(b.clone())),
        }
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
