//! The standby loop: a robot between trials. Its [`Localizer`] runs on the
//! world's sensors at 14 Hz, so the robot is localized whenever the agent
//! runs; its motors are not commanded (a ROS 2 base stays free for other
//! tools, a simulated robot stands still). Like the trial runner it visits
//! only the milliseconds where an EKF tick is due and lets the world
//! advance in between; on a simulated world it is deterministic.

use crate::localizer::{Localizer, Sensing};
use crate::trial::Estimate;
use crate::world::{Clock, GroundTruth, World};

pub struct Standby<W: World> {
    world: W,
    loc: Localizer,
    /// Milliseconds since the standby began (the world's clock).
    k: u64,
}

impl<W: World> Standby<W> {
    /// The robot in `world` (at time 0), localized by `loc`.
    pub fn new(world: W, loc: Localizer) -> Self {
        Self { world, loc, k: 0 }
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

    /// When the next EKF tick is due [s].
    pub fn next_event_time(&self) -> f64 {
        self.loc.next_tick_k(self.k) as f64 * 1e-3
    }

    /// Runs the localizer to `t_end`.
    pub fn advance_to(&mut self, t_end: f64) {
        let k_end = (t_end * 1000.0).round() as u64;
        while self.k < k_end {
            let t = self.time();
            self.loc.step(&mut self.world, t);
            self.k = self.loc.next_tick_k(self.k).min(k_end);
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
        let mut s = Standby::new(world, Localizer::unfixed(EkfParams::default(), o.frame(), Pose::new(-1.0, 2.7, 0.7)));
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
}
