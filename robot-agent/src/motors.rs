//! The motor interface the agent drives, and its mock implementation.
//!
//! **The contract.** The onboard loop calls [`Motors::command`] once per
//! motor period (25 Hz, [`crate::control::MOTOR_PERIOD_S`]) with a command
//! already within the controller's limits, and zero whenever the robot must
//! stand still (e-stop, watchdog, geofence, GNSS loss, a silent sensor, the
//! trial's end). It reads [`Motors::odometry`], the body twist the wheels
//! measure, at the EKF's rate (14 Hz). A driver holds the
//! last command until the next one and must itself stop the wheels if no
//! command arrives within its own timeout (as ros2_control's
//! `cmd_vel_timeout`), and must command zero when it is dropped. A driver
//! that cannot reach its motors keeps returning its last counts; the loop's
//! safety layer, not the driver, decides to stop. [`SimMotors`] puts a
//! simulated plant and its encoders (through [`WheelOdometry`], as a
//! skid-steer odometry node would) behind the trait; the ROS 2 bridge
//! (`crate::ros2::world`) puts a base's `/cmd_vel` and `/odom` behind it.

use crate::geometry::{Pose, Twist};
pub use crate::sensors::encoder::EncoderCounts;
use crate::sensors::encoder::WheelOdometry;
use crate::sim::icr::IcrPlant;
use crate::sim::{DynamicPlant, Plant, PlantKind, PlantState, PlatformParams, Terrain};

/// What the agent needs from its motors.
pub trait Motors: Send {
    /// Sends a body command; the motors hold it until the next one.
    fn command(&mut self, cmd: Twist);
    /// The body twist the wheels measured since the previous call, at the
    /// world's time `t` [s]; None when there is no new measurement.
    fn odometry(&mut self, t: f64) -> Option<Twist>;
}

/// Mock motors: a simulated robot on simulated ground.
pub struct SimMotors {
    plant: Box<dyn Plant>,
    pub terrain: Terrain,
    odometry: WheelOdometry,
}

impl SimMotors {
    /// The plant of `kind` at `start`; its odometry assumes the effective
    /// track `odometry_track` [m] (χ·B).
    pub fn new(kind: PlantKind, params: PlatformParams, start: Pose, terrain: Terrain, odometry_track: f64) -> Self {
        let odometry = WheelOdometry::new(params.counts_per_wheel_rev(), params.wheel_radius, odometry_track);
        let plant: Box<dyn Plant> = match kind {
            PlantKind::Dynamic => Box::new(DynamicPlant::new(params, start)),
            PlantKind::Icr => Box::new(IcrPlant::new(params, start)),
        };
        Self { plant, terrain, odometry }
    }

    /// Advances the simulated physics (the simulator's clock, not the agent's).
    pub fn advance(&mut self, dt: f64) {
        self.plant.step(dt, &self.terrain);
    }

    /// Ground truth.
    pub fn truth(&self) -> &PlantState {
        self.plant.state()
    }

    /// The cumulative encoder counts (2048 CPR on the motor shaft).
    pub fn encoders(&self) -> EncoderCounts {
        let p = self.plant.params();
        let per_rad = p.counts_per_wheel_rev() / std::f64::consts::TAU;
        let a = self.plant.state().wheel_angle;
        EncoderCounts { left: (a[0] * per_rad).floor() as i64, right: (a[1] * per_rad).floor() as i64 }
    }
}

impl Motors for SimMotors {
    fn command(&mut self, cmd: Twist) {
        self.plant.set_command(cmd);
    }

    fn odometry(&mut self, t: f64) -> Option<Twist> {
        let counts = self.encoders();
        self.odometry.update(t, counts)
    }
}
