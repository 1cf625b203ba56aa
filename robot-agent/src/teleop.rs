//! Teleoperation's rules on the robot: whatever a driver sends, the twist
//! that reaches the motors is capped in speed and acceleration, is zero
//! within [`TeleopLimits::deadman_s`] of the last command (a closed tab, a
//! dropped link), is zero at once on a stop, and never carries the robot
//! out of its [`Fence`]. Pure: the standby loop ([`crate::standby`]) feeds
//! it commands and its clock, and sends what [`Teleop::step`] gives.

use crate::geometry::{Pose, Twist};
use serde::{Deserialize, Serialize};

/// The geofence: the orchard's trees plus a margin, the same box a trial's
/// safety layer enforces ([`crate::trial::SafetyParams::geofence_margin_m`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fence {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
}

/// How far ahead a driven twist is looked at against the fence [s]: far
/// enough that the robot, with its command delay and its deceleration,
/// stops inside (the standby's tests drive it at the fence at 0.6 m/s).
pub const FENCE_LOOKAHEAD_S: f64 = 1.0;

impl Fence {
    /// The box `(x0, x1, y0, y1)` grown by `margin` [m] on every side.
    pub fn around((x0, x1, y0, y1): (f64, f64, f64, f64), margin: f64) -> Self {
        Self { x0: x0 - margin, x1: x1 + margin, y0: y0 - margin, y1: y1 + margin }
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }

    /// How far (x, y) is outside the fence [m] (0 inside).
    fn outside(&self, x: f64, y: f64) -> f64 {
        let dx = (self.x0 - x).max(x - self.x1).max(0.0);
        let dy = (self.y0 - y).max(y - self.y1).max(0.0);
        dx.hypot(dy)
    }

    /// Whether driving `cmd` from `pose` is allowed: where it takes the
    /// robot in [`FENCE_LOOKAHEAD_S`] is inside the fence, or (for a robot
    /// already outside) closer to it. A robot at the fence can always be
    /// driven back in, never further out.
    pub fn allows(&self, pose: &Pose, cmd: Twist) -> bool {
        let (x, y) = (pose.x + cmd.v * pose.theta.cos() * FENCE_LOOKAHEAD_S, pose.y + cmd.v * pose.theta.sin() * FENCE_LOOKAHEAD_S);
        self.contains(x, y) || self.outside(x, y) < self.outside(pose.x, pose.y)
    }
}

/// The caps of a driven robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeleopLimits {
    /// Top |v| [m/s]. Default 0.6.
    pub max_v: f64,
    /// Top |ω| [rad/s]. Default 0.8.
    pub max_omega: f64,
    /// Top |dv/dt| [m/s²]. Default 0.5.
    pub accel_v: f64,
    /// Top |dω/dt| [rad/s²]. Default 1.5.
    pub accel_omega: f64,
    /// Zero twist when no command came for this long [s]. Default 0.25.
    pub deadman_s: f64,
}

impl Default for TeleopLimits {
    fn default() -> Self {
        Self { max_v: 0.6, max_omega: 0.8, accel_v: 0.5, accel_omega: 1.5, deadman_s: 0.25 }
    }
}

/// A driven robot's command state.
#[derive(Debug, Clone)]
pub struct Teleop {
    limits: TeleopLimits,
    /// The driver's last command, capped, and when it came [s].
    target: Twist,
    last: Option<f64>,
    /// What was sent last.
    out: Twist,
}

impl Teleop {
    pub fn new(limits: TeleopLimits) -> Self {
        Self { limits, target: Twist::ZERO, last: None, out: Twist::ZERO }
    }

    pub fn limits(&self) -> &TeleopLimits {
        &self.limits
    }

    /// A driver's command at time `t`, within the robot's caps and the
    /// tighter `max` the server sends (|v|, |ω|, from the robot's
    /// settings); a non-finite component is zero.
    pub fn command(&mut self, t: f64, cmd: Twist, max: Twist) {
        let top = |own: f64, sent: f64| if sent.is_finite() { own.min(sent.abs()) } else { own };
        let cap = |x: f64, m: f64| if x.is_finite() { x.clamp(-m, m) } else { 0.0 };
        self.target = Twist::new(cap(cmd.v, top(self.limits.max_v, max.v)), cap(cmd.omega, top(self.limits.max_omega, max.omega)));
        self.last = Some(t);
    }

    /// What was sent last.
    pub fn output(&self) -> Twist {
        self.out
    }

    /// Whether a command came within the deadman time of `t`.
    pub fn alive(&self, t: f64) -> bool {
        self.last.is_some_and(|l| t - l <= self.limits.deadman_s)
    }

    /// The twist to send at `t`, `dt` after the previous call: the target
    /// reached at the acceleration caps, or zero at once once the deadman
    /// time has passed.
    pub fn step(&mut self, t: f64, dt: f64) -> Twist {
        if !self.alive(t) {
            self.target = Twist::ZERO;
            self.out = Twist::ZERO;
            return self.out;
        }
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        let toward = |from: f64, to: f64, rate: f64| from + (to - from).clamp(-rate * dt, rate * dt);
        self.out = Twist::new(toward(self.out.v, self.target.v, self.limits.accel_v), toward(self.out.omega, self.target.omega, self.limits.accel_omega));
        self.out
    }

    /// The motors were held at zero (by the fence, a sensor): the twist
    /// ramps up from zero again, at the acceleration caps.
    pub fn hold(&mut self) {
        self.out = Twist::ZERO;
    }

    /// A stop (e-stop, a trial, the lease ended): zero now, and no command
    /// until the next one.
    pub fn stop(&mut self) {
        self.target = Twist::ZERO;
        self.out = Twist::ZERO;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const FREE: Twist = Twist { v: f64::INFINITY, omega: f64::INFINITY };

    #[test]
    fn the_fence_lets_a_robot_back_in_and_never_further_out() {
        let f = Fence::around((0.0, 10.0, 0.0, 5.0), 1.0);
        let inside = Pose::new(5.0, 2.0, 0.0);
        assert!(f.allows(&inside, Twist::new(0.6, 0.0)));
        let at_edge = Pose::new(10.9, 2.0, 0.0);
        assert!(!f.allows(&at_edge, Twist::new(0.6, 0.0)), "out through the east side");
        assert!(f.allows(&at_edge, Twist::new(-0.6, 0.0)), "reversing back in");
        assert!(f.allows(&at_edge, Twist::new(0.0, 0.8)), "turning on the spot");
        let outside = Pose::new(12.0, 2.0, std::f64::consts::PI);
        assert!(f.allows(&outside, Twist::new(0.6, 0.0)), "facing in, driving in");
        assert!(!f.allows(&outside, Twist::new(-0.6, 0.0)), "reversing further out");
    }

    #[test]
    fn the_server_caps_are_never_looser_than_the_robots() {
        let mut t = Teleop::new(TeleopLimits::default());
        t.command(0.0, Twist::new(5.0, -5.0), Twist::new(0.3, 0.5));
        let (mut top_v, mut top_w) = (0.0f64, 0.0f64);
        for i in 1..=100 {
            let o = t.step(i as f64 * 0.002, 0.02);
            (top_v, top_w) = (top_v.max(o.v.abs()), top_w.max(o.omega.abs()));
        }
        assert!((top_v - 0.3).abs() < 1e-12 && (top_w - 0.5).abs() < 1e-12, "{top_v} {top_w}");
        let mut out = Twist::ZERO;
        t.command(0.3, Twist::new(5.0, 0.0), Twist::new(9.0, f64::NAN));
        for i in 1..=100 {
            out = t.step(0.3 + i as f64 * 0.002, 0.02);
        }
        assert!((out.v - 0.6).abs() < 1e-12, "the robot's own 0.6 m/s holds: {out:?}");
    }

    #[test]
    fn the_deadman_zeroes_the_twist_within_its_time() {
        let mut t = Teleop::new(TeleopLimits::default());
        t.command(0.0, Twist::new(0.5, 0.0), FREE);
        let mut now = 0.0;
        let mut last = Twist::ZERO;
        while now < 0.24 {
            now += 0.04;
            last = t.step(now, 0.04);
        }
        assert!(last.v > 0.0, "driving while commands are fresh: {last:?}");
        assert_eq!(t.step(0.26, 0.02), Twist::ZERO, "zero 250 ms after the last command");
        assert_eq!(t.step(0.30, 0.04), Twist::ZERO);
        t.command(0.31, Twist::new(0.5, 0.0), FREE);
        assert!(t.step(0.35, 0.04).v > 0.0, "a new command drives again");
        t.stop();
        assert_eq!(t.step(0.36, 0.01), Twist::ZERO, "a stop is at once");
    }

    proptest! {
        /// Whatever a driver sends, at whatever rate: the output is finite,
        /// within the caps, and changes no faster than the acceleration caps.
        #[test]
        fn the_output_stays_within_the_caps(cmds in proptest::collection::vec((-1e6f64..1e6, -1e6f64..1e6, 0.0f64..0.3, any::<bool>()), 1..200)) {
            let l = TeleopLimits::default();
            let mut t = Teleop::new(l);
            let (mut now, mut prev) = (0.0, Twist::ZERO);
            for (v, w, dt, send) in cmds {
                now += dt;
                if send {
                    t.command(now, Twist::new(if v.abs() > 9e5 { f64::NAN } else { v }, w), FREE);
                }
                let out = t.step(now, dt);
                prop_assert!(out.v.is_finite() && out.omega.is_finite());
                prop_assert!(out.v.abs() <= l.max_v + 1e-12 && out.omega.abs() <= l.max_omega + 1e-12);
                if out != Twist::ZERO {
                    prop_assert!((out.v - prev.v).abs() <= l.accel_v * dt + 1e-12, "{:?} → {:?} in {}", prev, out, dt);
                    prop_assert!((out.omega - prev.omega).abs() <= l.accel_omega * dt + 1e-12);
                }
                prev = out;
            }
        }
    }
}
