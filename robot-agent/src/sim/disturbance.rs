//! The world's disturbance parameters: how slippery and draggy the ground
//! is, how patchy, how noisy the GNSS, and how slow and late the motors. These are the knobs that
//! `scripts/calibrate_twin.py` fits (least squares on the paper's NMPC row
//! of Tables 2 and 3, over seeds) and `docs/plant.md` records. The defaults
//! are the physics-based values of `docs/plant.md`, before any fit; each
//! field says the range it may take (a datasheet's or the literature's).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Disturbance {
    /// Scales μ_peak and μ_lateral of every ground kind; below 1 is
    /// slipperier ground. Range 0.5–1.3 (the spread of the field values in
    /// `shared/research/plant-models.md` §2 around the defaults).
    pub friction: f64,
    /// Scales the rolling resistance C_rr of every kind. Range 0.5–2.0.
    pub rolling: f64,
    /// Patches of other ground kinds on the base ground. Range 0–40.
    pub patches: usize,
    /// Scales the patch radii (1–4 m at 1). Range 0.5–2.0.
    pub patch_radius: f64,
    /// RTK-fixed horizontal noise σ per axis [m]. The Reach RS+ datasheet
    /// gives 7 mm + 1 ppm; multipath under canopy adds to it. Range
    /// 0.007–0.05.
    pub gnss_fixed_sigma: f64,
    /// Mean time in RTK fixed before a drop to float [s]. Range 30–3000.
    pub gnss_fixed_mean_s: f64,
    /// GNSS outages (canopy, a building): no fix at all for this long
    /// [s], once every `gnss_outage_every_s`; the receiver comes back in
    /// float. 0 (the default) is none. Range 0–50, under the safety
    /// layer's 60 s GNSS-loss stop.
    pub gnss_outage_s: f64,
    /// The outages' period [s]; the first starts half a period in.
    /// Range 60–600.
    pub gnss_outage_every_s: f64,
    /// Scales the motor speed loops' first-order lag
    /// ([`PlatformParams::motor_tau`](crate::sim::PlatformParams), 0.15 s
    /// at 1). A field robot's loop on soft ground, with its drivetrain's
    /// backlash and tyre compliance, is slower than its bench figure.
    /// Range 0.5–6 (τ 0.075–0.9 s).
    pub actuator_lag: f64,
    /// Transport delay from the controller's command to the motors acting
    /// on it [s]: the serial or CAN link and the motor controllers' own
    /// cycle. 0 (the default) is none. Range 0–0.2 (five 25 Hz periods).
    pub command_delay_s: f64,
    /// The IMU's gyro white noise σ [rad/s], per sample at the 14 Hz the
    /// estimator takes it. 1e-3 is the UM7 ROS driver's 0.06 °/s
    /// ("obtained experimentally, no device spec exists"); a MEMS gyro of
    /// its class (MPU-6000: 0.30 °/√h angular random walk) gives 0.33e-3
    /// at 14 Hz, and vibration on a field chassis adds to it. Range
    /// 0.3e-3–3e-3.
    pub imu_gyro_noise: f64,
    /// σ of the IMU yaw's slowly wandering magnetic error [°] (τ 60 s):
    /// steel posts and wires in the rows bend the field. The UM7 ROS
    /// driver gives 3° per axis, from the datasheet's dynamic accuracy.
    /// Range 0.5–3.
    pub imu_yaw_error_deg: f64,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            friction: 1.0,
            rolling: 1.0,
            patches: 10,
            patch_radius: 1.0,
            gnss_fixed_sigma: 0.01,
            gnss_fixed_mean_s: 300.0,
            gnss_outage_s: 0.0,
            gnss_outage_every_s: 120.0,
            actuator_lag: 1.0,
            command_delay_s: 0.0,
            imu_gyro_noise: 1e-3,
            imu_yaw_error_deg: 1.0,
        }
    }
}

/// Why a disturbance was refused; names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("disturbance `{field}` must be in {range}, got {value}")]
pub struct DisturbanceError {
    pub field: &'static str,
    pub range: &'static str,
    pub value: f64,
}

impl Disturbance {
    /// Every field within its documented range.
    pub fn validate(&self) -> Result<(), DisturbanceError> {
        let check = |field: &'static str, range: &'static str, value: f64, lo: f64, hi: f64| {
            if value.is_finite() && (lo..=hi).contains(&value) {
                Ok(())
            } else {
                Err(DisturbanceError { field, range, value })
            }
        };
        check("friction", "[0.5, 1.3]", self.friction, 0.5, 1.3)?;
        check("rolling", "[0.5, 2.0]", self.rolling, 0.5, 2.0)?;
        check("patches", "[0, 40]", self.patches as f64, 0.0, 40.0)?;
        check("patch_radius", "[0.5, 2.0]", self.patch_radius, 0.5, 2.0)?;
        check("gnss_fixed_sigma", "[0.007, 0.05] m", self.gnss_fixed_sigma, 0.007, 0.05)?;
        check("gnss_fixed_mean_s", "[30, 3000] s", self.gnss_fixed_mean_s, 30.0, 3000.0)?;
        check("gnss_outage_s", "[0, 50] s", self.gnss_outage_s, 0.0, 50.0)?;
        check("gnss_outage_every_s", "[60, 600] s", self.gnss_outage_every_s, 60.0, 600.0)?;
        check("actuator_lag", "[0.5, 6]", self.actuator_lag, 0.5, 6.0)?;
        check("command_delay_s", "[0, 0.2] s", self.command_delay_s, 0.0, 0.2)?;
        check("imu_gyro_noise", "[0.0003, 0.003] rad/s", self.imu_gyro_noise, 0.0003, 0.003)?;
        check("imu_yaw_error_deg", "[0.5, 3] °", self.imu_yaw_error_deg, 0.5, 3.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_a_value_out_of_range_is_named() {
        Disturbance::default().validate().unwrap();
        let e = Disturbance { gnss_fixed_sigma: 0.2, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "gnss_fixed_sigma");
        assert!(Disturbance { friction: f64::NAN, ..Default::default() }.validate().is_err());
        let parsed: Disturbance = serde_json::from_str(r#"{"friction": 0.8}"#).unwrap();
        assert_eq!((parsed.friction, parsed.rolling), (0.8, 1.0));
        assert!(serde_json::from_str::<Disturbance>(r#"{"frction": 0.8}"#).is_err(), "a misspelt knob is refused");
        assert_eq!(Disturbance { command_delay_s: 0.5, ..Default::default() }.validate().unwrap_err().field, "command_delay_s");
        assert_eq!(Disturbance { actuator_lag: 0.0, ..Default::default() }.validate().unwrap_err().field, "actuator_lag");
        assert_eq!(Disturbance { imu_gyro_noise: 0.01, ..Default::default() }.validate().unwrap_err().field, "imu_gyro_noise");
        assert_eq!(Disturbance { imu_yaw_error_deg: 0.0, ..Default::default() }.validate().unwrap_err().field, "imu_yaw_error_deg");
    }
}
