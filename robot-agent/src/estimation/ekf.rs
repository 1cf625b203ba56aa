//! The localization EKF of Section 3.2, in the manner of robot_localization
//! in `two_d_mode`, run at 14 Hz.
//!
//! State `X = [x, y, θ, v, ω, b_g]`: planar pose in `map`, body forward
//! speed and yaw rate, and the gyro bias. Prediction is the unicycle with
//! random-walk velocities; measurements:
//!
//! | sensor | h(X) | σ |
//! |---|---|---|
//! | wheel odometry | [v, ω] | v: 0.03 + 0.1|v| m/s; ω: 0.05 + 0.5|ω| rad/s (skid) |
//! | gyro | ω + b_g | 2e-3 rad/s |
//! | IMU yaw | θ (innovation wrapped) | 0.05 rad |
//! | GNSS | [x, y] | by GGA quality: 4 → 0.015 m, 5 → 0.3 m, 1/2 → 2 m |
//!
//! **Gating.** A GNSS fix whose Mahalanobis distance exceeds the 99.9 %
//! χ² bound (13.8 at 2 DoF) is rejected. **Recovery:** after
//! `max_rejections` consecutive rejections (≈ 2 s at 5 Hz) the position
//! covariance is inflated to the measurement's and the fix is applied, so a
//! filter that drifted in a GNSS outage cannot lock itself out.

use crate::geometry::{wrap_angle, Pose, Twist};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

type M6 = SMatrix<f64, 6, 6>;
type V6 = SVector<f64, 6>;

/// Noise settings. Defaults are the table above and `plant-models.md` §4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EkfParams {
    /// Position process noise [(m)²/s] (slip the model does not know).
    pub q_xy: f64,
    /// Longitudinal slip on soft ground, σ as a fraction of the speed.
    /// Adds `2τ(σ_s v)²` along the body x axis (τ = 1 s correlation).
    pub slip_sigma: f64,
    /// Skid in turns: σ of the ICR's shift along the body [m]. A skid-steer's
    /// lateral velocity is `−x_ICR ω` (Mandow et al. 2007), which the
    /// unicycle prediction sets to zero. Adds `2τ(σ_icr ω)²` along body y.
    pub icr_sigma: f64,
    /// Heading process noise [(rad)²/s].
    pub q_theta: f64,
    /// Speed random walk [(m/s²)² s].
    pub q_v: f64,
    /// Yaw-rate random walk [(rad/s²)² s].
    pub q_w: f64,
    /// Gyro bias random walk [(rad/s)²/s].
    pub q_b: f64,
    pub gyro_sigma: f64,
    pub yaw_sigma: f64,
    pub gnss_sigma_fixed: f64,
    pub gnss_sigma_float: f64,
    pub gnss_sigma_single: f64,
    /// χ² gate for 2-DoF GNSS innovations. Default 13.8 (99.9 %).
    pub gate: f64,
    /// Consecutive rejections before recovery. Default 10.
    pub max_rejections: u32,
}

impl Default for EkfParams {
    fn default() -> Self {
        Self {
            q_xy: 0.02f64.powi(2),
            slip_sigma: 0.1,
            icr_sigma: 0.2,
            q_theta: 0.01f64.powi(2),
            q_v: 0.5f64.powi(2),
            q_w: 0.5f64.powi(2),
            q_b: 1e-4f64.powi(2),
            gyro_sigma: 2e-3,
            yaw_sigma: 0.05,
            gnss_sigma_fixed: 0.015,
            gnss_sigma_float: 0.3,
            gnss_sigma_single: 2.0,
            gate: 13.8,
            max_rejections: 10,
        }
    }
}

/// What happened to a GNSS fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GnssUpdate {
    Accepted,
    Rejected,
    /// Accepted after a run of rejections, with the covariance reset.
    Recovered,
    /// No usable fix (quality 0 or unknown).
    Skipped,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct Ekf {
    pub p: EkfParams,
    x: V6,
    cov: M6,
    rejections: u32,
    /// Normalised innovation squared of the last accepted GNSS update.
    pub last_nis: Option<f64>,
}

impl Ekf {
    /// Starts at `pose` at rest with modest uncertainty.
    pub fn new(p: EkfParams, pose: Pose) -> Self {
        let x = V6::from_column_slice(&[pose.x, pose.y, pose.theta, 0.0, 0.0, 0.0]);
        let cov = M6::from_diagonal(&V6::from_column_slice(&[0.05f64.powi(2), 0.05f64.powi(2), 0.05f64.powi(2), 0.01, 0.01, 0.005f64.powi(2)]));
        Self { p, x, cov, rejections: 0, last_nis: None }
    }

    /// Starts at `pose` at rest, the position known to `sigma_xy` [m] and the
    /// heading to `sigma_yaw` [rad] (a robot switched on where nobody
    /// said: the first fix and IMU yaw then pull it in, not past the gate).
    pub fn uncertain(p: EkfParams, pose: Pose, sigma_xy: f64, sigma_yaw: f64) -> Self {
        let mut f = Self::new(p, pose);
        f.cov[(0, 0)] = sigma_xy * sigma_xy;
        f.cov[(1, 1)] = sigma_xy * sigma_xy;
        f.cov[(2, 2)] = sigma_yaw * sigma_yaw;
        f
    }

    pub fn pose(&self) -> Pose {
        Pose::new(self.x[0], self.x[1], self.x[2])
    }

    /// The pose predicted `dt` seconds past the last update, without
    /// changing the filter: robot_localization's `predict_to_current_time`.
    /// Consumers between two 14 Hz ticks use this, so that the estimate is
    /// not up to 71 ms old (6 cm at 0.85 m/s).
    pub fn pose_ahead(&self, dt: f64) -> Pose {
        let (v, w) = (self.x[3], self.x[4]);
        let (s, c) = (self.x[2] + 0.5 * w * dt).sin_cos();
        Pose::new(self.x[0] + v * c * dt, self.x[1] + v * s * dt, self.x[2] + w * dt)
    }

    pub fn twist(&self) -> Twist {
        Twist::new(self.x[3], self.x[4])
    }

    pub fn gyro_bias(&self) -> f64 {
        self.x[5]
    }

    /// The 3×3 pose covariance (x, y, θ).
    pub fn pose_covariance(&self) -> SMatrix<f64, 3, 3> {
        self.cov.fixed_view::<3, 3>(0, 0).into_owned()
    }

    pub fn covariance(&self) -> &M6 {
        &self.cov
    }

    pub fn state(&self) -> &V6 {
        &self.x
    }

    /// Prediction over dt: the unicycle integrated at the mid-point
    /// heading (second-order accurate on arcs).
    pub fn predict(&mut self, dt: f64) {
        let (v, w) = (self.x[3], self.x[4]);
        let (s, c) = (self.x[2] + 0.5 * w * dt).sin_cos();
        let mean = self.pose_ahead(dt);
        (self.x[0], self.x[1], self.x[2]) = (mean.x, mean.y, mean.theta);
        let mut f = M6::identity();
        f[(0, 2)] = -v * s * dt;
        f[(0, 3)] = c * dt;
        f[(0, 4)] = -0.5 * v * s * dt * dt;
        f[(1, 2)] = v * c * dt;
        f[(1, 3)] = s * dt;
        f[(1, 4)] = 0.5 * v * c * dt * dt;
        f[(2, 4)] = dt;
        let mut q = M6::from_diagonal(&V6::from_column_slice(&[self.p.q_xy, self.p.q_xy, self.p.q_theta, self.p.q_v, self.p.q_w, self.p.q_b]));
        // Slip and skid, in the body frame, rotated into `map`.
        let tau = 1.0;
        let along = 2.0 * tau * (self.p.slip_sigma * v).powi(2);
        let lateral = 2.0 * tau * (self.p.icr_sigma * w).powi(2);
        q[(0, 0)] += along * c * c + lateral * s * s;
        q[(1, 1)] += along * s * s + lateral * c * c;
        q[(0, 1)] += (along - lateral) * s * c;
        q[(1, 0)] = q[(0, 1)];
        let q = q * dt;
        self.cov = f * self.cov * f.transpose() + q;
    }

    /// Generic linear update with Joseph form; `wrap` marks innovation rows
    /// that are angles. Returns the NIS.
    fn update<const M: usize>(&mut self, h: SMatrix<f64, M, 6>, mut nu: SVector<f64, M>, r: SMatrix<f64, M, M>, wrap: [bool; M]) -> f64 {
        for i in 0..M {
            if wrap[i] {
                nu[i] = wrap_angle(nu[i]);
            }
        }
        let s = h * self.cov * h.transpose() + r;
        let Some(si) = s.try_inverse() else {
            return f64::INFINITY;
        };
        let k = self.cov * h.transpose() * si;
        self.x += k * nu;
        let ikh = M6::identity() - k * h;
        self.cov = ikh * self.cov * ikh.transpose() + k * r * k.transpose();
        (nu.transpose() * si * nu)[(0, 0)]
    }

    /// Wheel odometry (v, ω) from the encoders.
    pub fn update_wheels(&mut self, odom: Twist) {
        let mut h = SMatrix::<f64, 2, 6>::zeros();
        h[(0, 3)] = 1.0;
        h[(1, 4)] = 1.0;
        let nu = SVector::<f64, 2>::new(odom.v - self.x[3], odom.omega - self.x[4]);
        let sv = 0.03 + 0.1 * odom.v.abs();
        let sw = 0.05 + 0.5 * odom.omega.abs();
        self.update(h, nu, SMatrix::<f64, 2, 2>::from_diagonal(&SVector::<f64, 2>::new(sv * sv, sw * sw)), [false; 2]);
    }

    /// Gyro yaw rate (bias included).
    pub fn update_gyro(&mut self, rate: f64) {
        let mut h = SMatrix::<f64, 1, 6>::zeros();
        h[(0, 4)] = 1.0;
        h[(0, 5)] = 1.0;
        let nu = SVector::<f64, 1>::new(rate - self.x[4] - self.x[5]);
        self.update(h, nu, SMatrix::<f64, 1, 1>::new(self.p.gyro_sigma.powi(2)), [false]);
    }

    /// IMU yaw, wrapped; the innovation is wrapped, θ stays continuous.
    pub fn update_yaw(&mut self, yaw: f64) {
        let mut h = SMatrix::<f64, 1, 6>::zeros();
        h[(0, 2)] = 1.0;
        let nu = SVector::<f64, 1>::new(yaw - self.x[2]);
        self.update(h, nu, SMatrix::<f64, 1, 1>::new(self.p.yaw_sigma.powi(2)), [true]);
    }

    /// GNSS position in `map` with its GGA quality; gated. The position's
    /// σ is the one configured for its quality.
    pub fn update_gnss(&mut self, x: f64, y: f64, quality: u8) -> GnssUpdate {
        self.update_gnss_with(x, y, quality, None)
    }

    /// [`Ekf::update_gnss`] with the receiver's own horizontal σ [m] when it
    /// reports one (a NavSatFix whose covariance type is known), floored at
    /// 5 mm; skipped for quality 0 either way.
    pub fn update_gnss_with(&mut self, x: f64, y: f64, quality: u8, reported_sigma: Option<f64>) -> GnssUpdate {
        let by_quality = match quality {
            4 => self.p.gnss_sigma_fixed,
            5 => self.p.gnss_sigma_float,
            1 | 2 => self.p.gnss_sigma_single,
            _ => return GnssUpdate::Skipped,
        };
        let sigma = reported_sigma.filter(|s| s.is_finite() && *s > 0.0).map_or(by_quality, |s| s.max(0.005));
        let mut h = SMatrix::<f64, 2, 6>::zeros();
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        let r = SMatrix::<f64, 2, 2>::identity() * sigma * sigma;
        let nu = SVector::<f64, 2>::new(x - self.x[0], y - self.x[1]);
        let s = h * self.cov * h.transpose() + r;
        let d2 = s.try_inverse().map(|si| (nu.transpose() * si * nu)[(0, 0)]).unwrap_or(f64::INFINITY);
        if d2 > self.p.gate {
            self.rejections += 1;
            if self.rejections < self.p.max_rejections {
                return GnssUpdate::Rejected;
            }
            // Recovery: forget what we believed about position.
            for i in 0..2 {
                for j in 0..6 {
                    self.cov[(i, j)] = 0.0;
                    self.cov[(j, i)] = 0.0;
                }
                self.cov[(i, i)] = (4.0 * sigma).powi(2) + nu.norm_squared();
            }
            self.rejections = 0;
            self.last_nis = Some(self.update(h, nu, r, [false; 2]));
            return GnssUpdate::Recovered;
        }
        self.rejections = 0;
        self.last_nis = Some(self.update(h, nu, r, [false; 2]));
        GnssUpdate::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outliers_are_gated_and_a_persistent_jump_recovers() {
        let mut f = Ekf::new(EkfParams::default(), Pose::default());
        for _ in 0..20 {
            f.predict(1.0 / 14.0);
            assert_eq!(f.update_gnss(0.0, 0.0, 4), GnssUpdate::Accepted);
        }
        f.predict(1.0 / 14.0);
        assert_eq!(f.update_gnss(3.0, 0.0, 4), GnssUpdate::Rejected);
        assert!(f.pose().x.abs() < 0.01);
        let mut last = GnssUpdate::Rejected;
        for _ in 0..12 {
            f.predict(1.0 / 14.0);
            last = f.update_gnss(3.0, 0.0, 4);
            if last == GnssUpdate::Recovered {
                break;
            }
        }
        assert_eq!(last, GnssUpdate::Recovered);
        assert!((f.pose().x - 3.0).abs() < 0.1, "{:?}", f.pose());
        assert_eq!(f.update_gnss(3.0, 0.0, 0), GnssUpdate::Skipped);
    }

    /// A filter that has learnt (v, ω) from the wheels.
    fn moving(v: f64, w: f64) -> Ekf {
        let mut f = Ekf::new(EkfParams::default(), Pose::new(1.0, 2.0, 0.5));
        for _ in 0..50 {
            f.predict(1.0 / 14.0);
            f.update_wheels(Twist::new(v, w));
            f.update_gyro(w);
        }
        f
    }

    #[test]
    fn pose_ahead_is_the_prediction_and_leaves_the_filter_alone() {
        let f = moving(0.8, 0.4);
        let before = f.pose();
        let ahead = f.pose_ahead(0.05);
        let mut g = f.clone();
        g.predict(0.05);
        assert!(ahead.distance_to(&g.pose()) < 1e-12 && (ahead.theta - g.pose().theta).abs() < 1e-12, "{ahead:?} vs {:?}", g.pose());
        assert_eq!(f.pose(), before);
        assert!(ahead.distance_to(&before) > 0.03, "0.05 s at 0.8 m/s moves 4 cm");
    }

    #[test]
    fn skid_in_turns_and_slip_with_speed_inflate_the_position_noise() {
        // Heading 0.5 rad: body axes are rotated in `map`; compare in the body frame.
        let lateral_and_along = |f: &Ekf| {
            let p = f.pose_covariance();
            let (s, c) = f.pose().theta.sin_cos();
            let along = c * c * p[(0, 0)] + 2.0 * s * c * p[(0, 1)] + s * s * p[(1, 1)];
            let lateral = s * s * p[(0, 0)] - 2.0 * s * c * p[(0, 1)] + c * c * p[(1, 1)];
            (lateral, along)
        };
        let step = |mut f: Ekf| {
            f.predict(0.2);
            lateral_and_along(&f)
        };
        let (lat0, along0) = lateral_and_along(&moving(0.5, 0.0));
        let (lat_straight, along_straight) = step(moving(0.5, 0.0));
        let (lat_turn, _) = step(moving(0.5, 0.5));
        assert!(lat_turn - lat0 > 2.0 * (lat_straight - lat0), "skid: {lat_turn} vs {lat_straight}");
        assert!(along_straight - along0 > 2.0 * 0.2 * EkfParams::default().q_xy, "slip: {along_straight} vs {along0}");
    }

    #[test]
    fn yaw_update_never_breaks_at_pi() {
        let mut f = Ekf::new(EkfParams::default(), Pose::new(0.0, 0.0, 3.1 + 2.0 * std::f64::consts::PI));
        f.update_yaw(-3.1);
        let th = f.pose().theta;
        assert!((th - (2.0 * std::f64::consts::PI + 3.1)).abs() < 0.1, "θ = {th}");
    }
}
