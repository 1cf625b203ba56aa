//! A UM7-like IMU: yaw and yaw rate.
//!
//! Gyro: white noise 1e-3 rad/s (the ROS driver's 0.06°/s), bias random
//! walk 1e-4 rad/s/√s from a small start-up bias, quantised to the UM7's
//! 1/16 °/s. Yaw: the UM7's magnetometer-aided estimate, reported wrapped to
//! (−π, π], with a slowly wandering magnetic error (Gauss–Markov, σ 1°,
//! τ 60 s), white noise 0.01 rad, quantised to 1/91.02°.

use rand::Rng;
use rand_distr::{Distribution, Normal};

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Yaw rate [rad/s].
    pub yaw_rate: f64,
    /// Yaw [rad], wrapped; None when the IMU does not estimate it (REP-145:
    /// orientation covariance −1).
    pub yaw: Option<f64>,
}

#[derive(Debug, Clone)]
pub struct ImuModel {
    pub gyro_noise: f64,
    pub gyro_bias_walk: f64,
    pub yaw_noise: f64,
    pub yaw_error_sigma: f64,
    pub yaw_error_tau: f64,
    bias: f64,
    yaw_error: f64,
}

impl ImuModel {
    pub fn new(rng: &mut impl Rng) -> Self {
        let bias = Normal::new(0.0, 0.002).unwrap().sample(rng);
        Self { gyro_noise: 1e-3, gyro_bias_walk: 1e-4, yaw_noise: 0.01, yaw_error_sigma: 1f64.to_radians(), yaw_error_tau: 60.0, bias, yaw_error: 0.0 }
    }

    /// Current gyro bias (ground truth, for tests).
    pub fn bias(&self) -> f64 {
        self.bias
    }

    /// Samples the IMU `dt` seconds after the previous sample.
    pub fn sample(&mut self, true_yaw: f64, true_rate: f64, dt: f64, rng: &mut impl Rng) -> ImuSample {
        let n = Normal::new(0.0, 1.0).unwrap();
        self.bias += self.gyro_bias_walk * dt.sqrt() * n.sample(rng);
        let phi = (-dt / self.yaw_error_tau).exp();
        self.yaw_error = phi * self.yaw_error + self.yaw_error_sigma * (1.0 - phi * phi).sqrt() * n.sample(rng);
        let q_rate = (1.0f64 / 16.0).to_radians();
        let q_yaw = (1.0f64 / 91.02).to_radians();
        let rate = true_rate + self.bias + self.gyro_noise * n.sample(rng);
        let yaw = crate::geometry::wrap_angle(true_yaw + self.yaw_error + self.yaw_noise * n.sample(rng));
        ImuSample { yaw_rate: (rate / q_rate).round() * q_rate, yaw: Some((yaw / q_yaw).round() * q_yaw) }
    }
}
