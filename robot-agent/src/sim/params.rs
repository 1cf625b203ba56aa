//! AROS platform parameters. Each value says where it comes from.
//!
//! The paper gives the exterior (31 × 38 × 75 in), 13-in agricultural tread
//! wheels, four 400 W Falcon 500 motors with 2048-CPR encoders and two
//! LiFePO4 packs (110 Ah in all). It gives no mass, track or gear ratio;
//! those are engineering estimates, reasoned below, and listed as such in
//! `docs/plant.md`.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlatformParams {
    /// Mass [kg]. Estimate: aluminium frame ≈ 30 kg, two 12 V 55 Ah LiFePO4
    /// ≈ 2 × 7 kg, four wheels ≈ 4 × 3 kg, motors + gearboxes ≈ 6 kg,
    /// Jetson, two LiDARs, GNSS, mast ≈ 10 kg: ≈ 72 kg; 75 kg used.
    pub mass: f64,
    /// Yaw inertia [kg m²]: box estimate m(L² + W²)/12 with the 0.97 × 0.79 m footprint.
    pub yaw_inertia: f64,
    /// Wheel radius [m]: 13-in wheels, 0.1651 m.
    pub wheel_radius: f64,
    /// Track width, wheel centre to centre [m]: 31-in width (0.79 m) less one
    /// wheel width (≈ 0.13 m).
    pub track: f64,
    /// Wheelbase [m]: 38-in length (0.97 m) less one wheel diameter (0.33 m).
    pub wheelbase: f64,
    /// Encoder counts per motor revolution (Falcon 500 integrated encoder).
    pub encoder_cpr: u32,
    /// Gearbox ratio, motor to wheel. Estimate: the Falcon's 6380 rpm free
    /// speed through 30:1 gives 2.2 m/s at the rim, leaving headroom over
    /// the 1 m/s command limit.
    pub gear_ratio: f64,
    /// First-order lag of the motor speed loop [s] (unsourced; 0.1–0.3 s typical).
    pub motor_tau: f64,
    /// Rim acceleration limit [m/s²] (unsourced; 1–2 m/s² typical).
    pub motor_accel_max: f64,
    /// Rim speed limit [m/s] (free speed through the gearbox).
    pub rim_speed_max: f64,
    /// Tyre vertical stiffness per wheel [N/m], for load modulation by
    /// ground unevenness (unsourced; soft agricultural tread).
    pub tyre_stiffness: f64,
    /// Regularisation speed of the friction laws [m/s]: the contact speed
    /// at which lateral friction reaches 76 % of Coulomb's, standing in for
    /// the lateral compliance of soft agricultural tread.
    pub friction_eps: f64,
}

impl Default for PlatformParams {
    fn default() -> Self {
        let mass = 75.0;
        Self {
            mass,
            yaw_inertia: mass * (0.97f64.powi(2) + 0.79f64.powi(2)) / 12.0,
            wheel_radius: 0.1651,
            track: 0.66,
            wheelbase: 0.64,
            encoder_cpr: 2048,
            gear_ratio: 30.0,
            motor_tau: 0.15,
            motor_accel_max: 1.5,
            rim_speed_max: 2.2,
            tyre_stiffness: 4000.0,
            friction_eps: 0.05,
        }
    }
}

impl PlatformParams {
    /// The most the body can be commanded: every rim at its top speed,
    /// straight (v) or spinning in place (ω = 2 v_rim / track).
    pub fn body_limits(&self) -> crate::control::Limits {
        crate::control::Limits { v_max: self.rim_speed_max, w_max: 2.0 * self.rim_speed_max / self.track }
    }

    /// Encoder counts per wheel revolution.
    pub fn counts_per_wheel_rev(&self) -> f64 {
        self.encoder_cpr as f64 * self.gear_ratio
    }

    /// Wheel positions (x, y) in the body frame: FL, FR, RL, RR.
    pub fn wheel_positions(&self) -> [(f64, f64); 4] {
        let (a, b) = (0.5 * self.wheelbase, 0.5 * self.track);
        [(a, b), (a, -b), (-a, b), (-a, -b)]
    }
}
