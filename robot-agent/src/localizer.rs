//! The localizer: the EKF ([`crate::estimation`]) fed by a world's sensors
//! at 14 Hz, whether a trial runs or not. It keeps what the safety layer
//! and the readiness checks ([`crate::readiness`]) need besides the pose:
//! the GNSS fix quality, how long the RTK fix has held, and when each
//! sensor last spoke.
//!
//! The trial runner ([`crate::trial::TrialRunner`]) and the standby loop
//! ([`crate::standby::Standby`]) both own one; the measurement handling is
//! this one piece of code. Times are on the owner's clock [s].

use crate::estimation::{Ekf, EkfParams};
use crate::geometry::Pose;
use crate::motors::Motors;
use crate::sensors::gnss::{GnssReading, LocalFrame, FIX_RTK};
use crate::trial::{Estimate, EKF_RATE_HZ};
use crate::world::Sensors;
use serde::{Deserialize, Serialize};

/// What a robot senses now, for its live status and the readiness checks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Sensing {
    /// How long the fix has been RTK fixed (GGA quality 4) without a break
    /// [s]; 0 when it is not.
    pub rtk_fixed_s: f64,
    /// Seconds since the last wheel odometry, IMU reading and GNSS
    /// observation; none when it never came.
    pub odometry_age_s: Option<f64>,
    pub imu_age_s: Option<f64>,
    pub gnss_age_s: Option<f64>,
    /// The estimate's position σ (mean of x and y) [m] and yaw σ [rad].
    pub sigma_xy_m: f64,
    pub sigma_yaw_rad: f64,
}

/// How well an agent that was just started knows its position [m] and
/// heading [rad] (1σ): not at all, on an orchard's scale.
pub const UNKNOWN_POSITION_M: f64 = 100.0;
pub const UNKNOWN_HEADING_RAD: f64 = std::f64::consts::PI;

#[derive(Debug, Clone)]
pub struct Localizer {
    frame: LocalFrame,
    ekf: Ekf,
    /// The last GNSS observation, until the next EKF tick.
    pending_gnss: Option<GnssReading>,
    fix: u8,
    last_fix_t: f64,
    /// When the current unbroken RTK fix began.
    rtk_since: Option<f64>,
    next_ekf: f64,
    last_ekf: f64,
    ticks: u64,
    /// Body speed from the last wheel odometry [m/s], to tell a stopped robot.
    odom_v: f64,
    last_odometry: Option<f64>,
    last_imu: Option<f64>,
    last_gnss: Option<f64>,
}

impl Localizer {
    /// A trial's localizer at `start` (time 0): the fix is taken as RTK
    /// until the first observation says otherwise, as the trial's GNSS-loss
    /// check counts from its start.
    pub fn new(params: EkfParams, frame: LocalFrame, start: Pose) -> Self {
        Self {
            frame,
            ekf: Ekf::new(params, start),
            pending_gnss: None,
            fix: FIX_RTK,
            last_fix_t: 0.0,
            rtk_since: None,
            next_ekf: 0.0,
            last_ekf: 0.0,
            ticks: 0,
            odom_v: 0.0,
            last_odometry: None,
            last_imu: None,
            last_gnss: None,
        }
    }

    /// A localizer that has heard nothing yet (the agent's start): no fix
    /// until a GNSS observation gives one, and `guess` known only to
    /// [`UNKNOWN_POSITION_M`] and [`UNKNOWN_HEADING_RAD`].
    pub fn unfixed(params: EkfParams, frame: LocalFrame, guess: Pose) -> Self {
        let ekf = Ekf::uncertain(params.clone(), guess, UNKNOWN_POSITION_M, UNKNOWN_HEADING_RAD);
        Self { fix: 0, ekf, ..Self::new(params, frame, guess) }
    }

    /// This localizer's pose, fix and sensor history carried to a new clock
    /// whose 0 is this one's `now`: the EKF restarts at the estimate (as
    /// robot_localization's `set_pose`), the rest keeps its age.
    pub fn carried(&self, now: f64) -> Self {
        let shift = |t: Option<f64>| t.map(|t| t - now);
        Self {
            frame: self.frame,
            ekf: Ekf::new(self.ekf.p.clone(), self.pose_at(now)),
            pending_gnss: None,
            fix: self.fix,
            last_fix_t: self.last_fix_t - now,
            rtk_since: shift(self.rtk_since),
            next_ekf: 0.0,
            last_ekf: 0.0,
            ticks: 0,
            odom_v: self.odom_v,
            last_odometry: shift(self.last_odometry),
            last_imu: shift(self.last_imu),
            last_gnss: shift(self.last_gnss),
        }
    }

    /// The first millisecond ≥ `k` + 1 at which an EKF tick is due.
    pub fn next_tick_k(&self, k: u64) -> u64 {
        let due = |k: u64| k as f64 * 1e-3 + 1e-9 >= self.next_ekf;
        let mut ekf = ((self.next_ekf - 1e-9) * 1000.0).ceil().max(0.0) as u64;
        while ekf > 0 && due(ekf - 1) {
            ekf -= 1;
        }
        while !due(ekf) {
            ekf += 1;
        }
        ekf.max(k + 1)
    }

    /// What is due at time `t` (the world is there): a new GNSS observation
    /// is taken; at an EKF tick the measurements are applied in the order
    /// of their time of validity.
    pub fn step<W: Motors + Sensors + ?Sized>(&mut self, world: &mut W, t: f64) {
        if let Some(g) = world.gnss() {
            self.pending_gnss = Some(g);
            self.last_gnss = Some(t);
        }
        let ekf_dt = 1.0 / EKF_RATE_HZ;
        if t + 1e-9 < self.next_ekf {
            return;
        }
        // Measurements in the order of their time of validity, as
        // robot_localization does: a fix from between two ticks is applied
        // at its own time (predict to it, correct, predict on), not as if it
        // were current, which would lag it by up to 1/14 s (6 cm at 0.85 m/s).
        let mut now = self.last_ekf;
        if let Some(g) = self.pending_gnss.take() {
            // A reading stamped in the future (a peer's clock ahead) is applied now.
            let t_fix = g.t.min(t);
            if t_fix > now {
                self.ekf.predict(t_fix - now);
                now = t_fix;
            }
            match g.observation.to_map(&self.frame) {
                Ok(f) => {
                    self.fix = f.quality;
                    self.last_fix_t = t_fix.max(self.last_fix_t);
                    self.ekf.update_gnss_with(f.x, f.y, f.quality, f.sigma);
                }
                Err(_) => self.fix = 0,
            }
            self.rtk_since = match (self.fix == FIX_RTK, self.rtk_since) {
                (true, Some(s)) => Some(s),
                (true, None) => Some(t_fix),
                (false, _) => None,
            };
        }
        if t > now {
            self.ekf.predict(t - now);
        }
        self.last_ekf = t;
        self.next_ekf += ekf_dt;
        self.ticks += 1;
        if let Some(o) = world.odometry(t) {
            self.odom_v = o.v;
            self.last_odometry = Some(t);
            self.ekf.update_wheels(o);
        }
        if let Some(sample) = world.imu(ekf_dt) {
            self.last_imu = Some(t);
            self.ekf.update_gyro(sample.yaw_rate);
            if let Some(yaw) = sample.yaw {
                self.ekf.update_yaw(yaw);
            }
        }
    }

    /// The EKF's pose predicted from its last tick to `t`.
    pub fn pose_at(&self, t: f64) -> Pose {
        self.ekf.pose_ahead(t - self.last_ekf)
    }

    /// The EKF's state at its last tick, and how many ticks it has run.
    pub fn estimate(&self) -> Estimate {
        let c = self.ekf.pose_covariance();
        Estimate { ticks: self.ticks, pose: self.ekf.pose(), twist: self.ekf.twist(), var_xy: 0.5 * (c[(0, 0)] + c[(1, 1)]), var_yaw: c[(2, 2)] }
    }

    /// The fix quality of the last observation (0 when it did not parse).
    pub fn fix(&self) -> u8 {
        self.fix
    }

    /// When the last fix (any quality) was valid.
    pub fn last_fix_t(&self) -> f64 {
        self.last_fix_t
    }

    /// Body speed from the last wheel odometry [m/s].
    pub fn odom_v(&self) -> f64 {
        self.odom_v
    }

    /// What the robot senses at `t`.
    pub fn sensing(&self, t: f64) -> Sensing {
        let age = |at: Option<f64>| at.map(|a| (t - a).max(0.0));
        let e = self.estimate();
        Sensing {
            rtk_fixed_s: if self.fix == FIX_RTK { self.rtk_since.map_or(0.0, |s| (t - s).max(0.0)) } else { 0.0 },
            odometry_age_s: age(self.last_odometry),
            imu_age_s: age(self.last_imu),
            gnss_age_s: age(self.last_gnss),
            sigma_xy_m: e.var_xy.max(0.0).sqrt(),
            sigma_yaw_rad: e.var_yaw.max(0.0).sqrt(),
        }
    }
}
