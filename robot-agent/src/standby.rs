//! The standby loop: a robot between trials. Its [`Localizer`] runs on the
//! world's sensors at 14 Hz, so the robot is localized whenever the agent
//! runs; its motors are not commanded (a ROS 2 base stays free for other
//! tools, a simulated robot stands still) unless a driver teleoperates it.
//! Like the trial runner it visits only the milliseconds where an EKF tick
//! (or, while driven, a 25 Hz motor tick) is due and lets the world advance
//! in between; on a simulated world it is deterministic.
//!
//! **Driven** ([`Standby::drive`]), the motors get [`Teleop::step`]'s twist
//! every motor period: capped, zero within the deadman time of the last
//! command, zero while it would leave the [`Fence`] or a sensor is silent.
//! A second after the last command's twist has come to zero the standby
//! lets go of the motors again (a simulated robot is parked).

use crate::geometry::Twist;
use crate::localizer::{Localizer, Sensing};
use crate::teleop::{Fence, Teleop, TeleopLimits};
use crate::trial::Estimate;
use crate::world::{Clock, GroundTruth, World};
use serde::{Deserialize, Serialize};

/// The motor period while driven [ms] (25 Hz, as in a trial).
const MOTOR_PERIOD_MS: u64 = 40;
/// How long the motors get zero after a drive ends before the standby lets go [s].
const LET_GO_S: f64 = 1.0;

/// Why a driven robot's twist is held at zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DriveBlock {
    /// The twist would carry the robot out of the geofence.
    Geofence,
    /// Wheel odometry or the IMU fell silent.
    Sensor,
    /// The e-stop is latched.
    Estop,
}

/// A driven robot's state, for the live status.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DriveStatus {
    /// Whether the driver's commands are fresh (within the deadman time).
    pub alive: bool,
    /// Why the twist is zero, if something holds it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blocked: Option<DriveBlock>,
}

struct Drive {
    teleop: Teleop,
    blocked: Option<DriveBlock>,
    /// When the twist came to zero with no fresh command [s].
    idle_since: Option<f64>,
}

pub struct Standby<W: World> {
    world: W,
    loc: Localizer,
    /// Milliseconds since the standby began (the world's clock).
    k: u64,
    fence: Fence,
    sensor_timeout_s: f64,
    limits: TeleopLimits,
    drive: Option<Drive>,
}

impl<W: World> Standby<W> {
    /// The robot in `world` (at time 0), localized by `loc`, driven (when it
    /// is) within `fence`.
    pub fn new(world: W, loc: Localizer, fence: Fence) -> Self {
        let sensor_timeout_s = crate::trial::SafetyParams::default().sensor_timeout_s;
        Self { world, loc, k: 0, fence, sensor_timeout_s, limits: TeleopLimits::default(), drive: None }
    }

    /// A driver's twist now, within the robot's caps and the tighter `max`
    /// of the robot's settings.
    pub fn drive(&mut self, cmd: Twist, max: Twist) {
        let t = self.time();
        let d = self.drive.get_or_insert_with(|| Drive { teleop: Teleop::new(self.limits), blocked: None, idle_since: None });
        d.teleop.command(t, cmd, max);
        d.idle_since = None;
    }

    /// The drive ends (the lease was released or broken): zero now.
    pub fn end_drive(&mut self) {
        if let Some(d) = self.drive.as_mut() {
            d.teleop.stop();
            self.world.command(Twist::ZERO);
        }
    }

    /// The e-stop: zero now, and every motor period until the drive lets go.
    pub fn estop(&mut self) {
        if let Some(d) = self.drive.as_mut() {
            d.teleop.stop();
            d.blocked = Some(DriveBlock::Estop);
            self.world.command(Twist::ZERO);
        }
    }

    /// Whether a driver commands the motors.
    pub fn driving(&self) -> bool {
        self.drive.is_some()
    }

    /// The twist sent last while driven, and the drive's state.
    pub fn drive_status(&self) -> Option<(Twist, DriveStatus)> {
        let t = self.time();
        self.drive.as_ref().map(|d| (d.teleop.output(), DriveStatus { alive: d.teleop.alive(t), blocked: d.blocked }))
    }

    /// A motor period while driven: the teleop's twist, unless the fence
    /// or a silent sensor holds it at zero.
    fn motors(&mut self, t: f64) {
        let Some(d) = self.drive.as_mut() else { return };
        let mut out = d.teleop.step(t, MOTOR_PERIOD_MS as f64 * 1e-3);
        let pose = self.loc.pose_at(t);
        if d.blocked == Some(DriveBlock::Estop) && !d.teleop.alive(t) {
            out = Twist::ZERO;
        } else if self.world.sensor_fault(self.sensor_timeout_s).is_some() {
            d.blocked = Some(DriveBlock::Sensor);
        } else if !self.fence.allows(&pose, out) {
            d.blocked = Some(DriveBlock::Geofence);
        } else {
            d.blocked = None;
        }
        if d.blocked.is_some() {
            out = Twist::ZERO;
            d.teleop.hold();
        }
        self.world.command(out);
        if out == Twist::ZERO && !d.teleop.alive(t) {
            let since = *d.idle_since.get_or_insert(t);
            if t - since >= LET_GO_S {
                self.drive = None;
                self.world.park();
            }
        }
    }

    /// The loop's time [s since the standby began].
    pub fn time(&self) -> f64 {
        self.k as f64 * 1e-3
    }

    /// The world's own time [s] (the wall clock's for a real robot).
    pub fn world_time(&self) -> f64 {
        self.world.now()
    }

    pub fn clock(&self) -> Clock {
        self.world.clock()
    }

    /// When the next EKF tick (or motor tick, while driven) is due [s].
    pub fn next_event_time(&self) -> f64 {
        self.next_k() as f64 * 1e-3
    }

    fn next_k(&self) -> u64 {
        let ekf = self.loc.next_tick_k(self.k);
        match self.drive {
            Some(_) => ekf.min((self.k / MOTOR_PERIOD_MS + 1) * MOTOR_PERIOD_MS),
            None => ekf,
        }
    }

    /// Runs the localizer (and the motors, while driven) to `t_end`.
    pub fn advance_to(&mut self, t_end: f64) {
        let k_end = (t_end * 1000.0).round() as u64;
        while self.k < k_end {
            let t = self.time();
            self.loc.step(&mut self.world, t);
            if self.k.is_multiple_of(MOTOR_PERIOD_MS) {
                self.motors(t);
            }
            self.k = self.next_k().min(k_end);
            self.world.advance_to(self.time());
        }
    }

    /// The EKF's state at its last tick.
    pub fn estimate(&self) -> Estimate {
        self.loc.estimate()
    }

    /// The pose now and the fix quality (for the live status).
    pub fn live(&self) -> (crate::geometry::Pose, u8) {
        (self.loc.pose_at(self.time()), self.loc.fix())
    }

    /// What the robot senses now.
    pub fn sensing(&self) -> Sensing {
        self.loc.sensing(self.time())
    }

    /// The localizer carried to a clock starting now (for the next trial).
    pub fn carried(&self) -> Localizer {
        self.loc.carried(self.time())
    }

    /// The simulator's truth now (None for a real robot).
    pub fn ground_truth(&self) -> Option<GroundTruth> {
        self.world.ground_truth()
    }

    /// A sensor silent for longer than `timeout_s`, as the world tells it.
    pub fn sensor_fault(&self, timeout_s: f64) -> Option<crate::world::SensorFault> {
        self.world.sensor_fault(timeout_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimation::EkfParams;
    use crate::geometry::Pose;
    use crate::geometry::Twist;
    use crate::orchard::Orchard;
    use crate::trial::TrialConfig;

    #[test]
    fn a_parked_simulated_robot_is_localized_and_gets_its_rtk_fix() {
        let cfg = TrialConfig::default();
        let truth = Pose::new(-3.0, 2.7, 1.2);
        let mut world = crate::trial::sim_world_at(&cfg, truth);
        world.hold();
        let o = Orchard::simcoe();
        // The EKF starts 2 m and 0.5 rad off; the GNSS pulls it in, the IMU's yaw turns it.
        let mut s = Standby::new(world, Localizer::unfixed(EkfParams::default(), o.frame(), Pose::new(-1.0, 2.7, 0.7)), Fence::around(o.extent(), 6.0));
        assert_eq!(s.live().1, 0, "no fix before the first observation");
        s.advance_to(30.0);
        let (est, fix) = s.live();
        assert_eq!(fix, 4);
        assert!(est.distance_to(&truth) < 0.1, "estimate {est:?}, truth {truth:?}");
        assert!(crate::geometry::wrap_angle(est.theta - truth.theta).abs() < 0.1, "estimate {est:?}, truth {truth:?}");
        let sense = s.sensing();
        assert!(sense.rtk_fixed_s > 25.0, "{sense:?}");
        assert!(sense.odometry_age_s.unwrap() < 0.1 && sense.imu_age_s.unwrap() < 0.1 && sense.gnss_age_s.unwrap() < 0.25, "{sense:?}");
        // Nothing commands the standing robot.
        assert!(s.ground_truth().unwrap().pose.distance_to(&truth) < 1e-9);
        // The estimate carries to the next clock with its fix history.
        let c = s.carried();
        assert!(c.pose_at(0.0).distance_to(&est) < 1e-9);
        assert!((c.sensing(0.0).rtk_fixed_s - sense.rtk_fixed_s).abs() < 1e-9);
    }

    fn parked(at: Pose) -> Standby<crate::world::SimWorld> {
        let cfg = TrialConfig::default();
        let mut world = crate::trial::sim_world_at(&cfg, at);
        world.hold();
        let o = Orchard::simcoe();
        let mut s = Standby::new(world, Localizer::unfixed(EkfParams::default(), o.frame(), at), Fence::around(o.extent(), 6.0));
        s.advance_to(10.0);
        s
    }

    const FREE: Twist = Twist { v: f64::INFINITY, omega: f64::INFINITY };

    #[test]
    fn a_driven_robot_moves_within_its_caps_and_stops_at_the_deadman() {
        let start = Pose::new(0.0, 0.0, 0.0);
        let mut s = parked(start);
        let mut top = 0.0f64;
        // 3 s of "full ahead" at 20 Hz: the cap is 0.6 m/s, reached at 0.5 m/s².
        for i in 1..=60 {
            s.drive(Twist::new(2.0, 0.0), FREE);
            s.advance_to(10.0 + i as f64 * 0.05);
            top = top.max(s.drive_status().unwrap().0.v);
        }
        assert!((top - 0.6).abs() < 1e-9, "capped at 0.6 m/s: {top}");
        let moved = s.ground_truth().unwrap().pose.distance_to(&start);
        assert!(moved > 0.8 && moved < 0.6 * 3.0, "{moved} m in 3 s");
        // The driver goes silent: zero within 250 ms, the robot stops, the standby lets go.
        let t_last = s.time();
        s.advance_to(t_last + 0.26);
        assert_eq!(s.drive_status().unwrap().0, Twist::ZERO);
        assert!(!s.drive_status().unwrap().1.alive);
        s.advance_to(t_last + 3.0);
        assert!(!s.driving(), "the standby let go of the motors");
        let rest = s.ground_truth().unwrap();
        assert!(rest.twist.v.abs() < 0.01, "{rest:?}");
        let p = rest.pose;
        s.advance_to(t_last + 10.0);
        assert!(s.ground_truth().unwrap().pose.distance_to(&p) < 1e-9, "parked again");
    }

    #[test]
    fn the_estop_zeroes_a_drive_and_the_fence_stops_it_at_the_edge() {
        let mut s = parked(Pose::new(0.0, 0.0, 0.0));
        for i in 1..=20 {
            s.drive(Twist::new(0.6, 0.0), FREE);
            s.advance_to(10.0 + i as f64 * 0.05);
        }
        assert!(s.drive_status().unwrap().0.v > 0.3);
        s.estop();
        let (cmd, st) = s.drive_status().unwrap();
        assert_eq!(cmd, Twist::ZERO);
        assert_eq!(st.blocked, Some(DriveBlock::Estop));

        // West of the orchard, facing out: driven at the fence, it stops there.
        let o = Orchard::simcoe();
        let fence = Fence::around(o.extent(), 6.0);
        let mut s = parked(Pose::new(fence.x0 + 1.0, 0.0, std::f64::consts::PI));
        let mut t = 10.0;
        for _ in 0..200 {
            t += 0.05;
            s.drive(Twist::new(0.6, 0.0), FREE);
            s.advance_to(t);
        }
        let truth = s.ground_truth().unwrap().pose;
        assert!(fence.contains(truth.x, truth.y), "held inside the fence: {truth:?} {fence:?}");
        assert_eq!(s.drive_status().unwrap().1.blocked, Some(DriveBlock::Geofence));
        // Reversing drives it back in.
        for _ in 0..40 {
            t += 0.05;
            s.drive(Twist::new(-0.6, 0.0), FREE);
            s.advance_to(t);
        }
        assert!(s.ground_truth().unwrap().pose.x > truth.x + 0.3);
        assert_eq!(s.drive_status().unwrap().1.blocked, None);
    }
}
