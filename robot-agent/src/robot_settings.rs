//! A robot's own settings: what must hold before a trial starts on it
//! ([`crate::readiness`]). The server stores them per robot
//! (`PATCH /api/v1/robots/{id}`); every field has a documented default and
//! is validated by [`RobotSettings::check`], which names the field.

use crate::control::check::{finite, non_negative, positive, ParamError};
use serde::{Deserialize, Serialize};

/// The settings, each with its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct RobotSettings {
    /// How long the RTK fix (GGA quality 4) must have held [s]. Default 5.
    pub rtk_hold_s: f64,
    /// Largest distance of the EKF's position from the path's first sample [m]. Default 0.5.
    pub start_tolerance_m: f64,
    /// Largest heading difference from the path's first sample [°]. Default 15.
    pub start_tolerance_deg: f64,
    /// Longest silence of wheel odometry and of the IMU [s]. Default 0.5
    /// (the onboard safety layer's sensor timeout).
    pub sensor_timeout_s: f64,
    /// Longest silence of the GNSS receiver [s]. Default 1 (five 5 Hz epochs).
    pub gnss_timeout_s: f64,
    /// Lowest state of charge, 0 to 1, when the robot reports one. Default 0.2.
    pub min_battery: f64,
    /// Least free disk under the spool [MB]. Default 100 (≈ 4 h of a
    /// trial's spooled samples).
    pub min_disk_free_mb: f64,
    /// Top |v| of a teleoperated robot [m/s]. Default 0.6 (the agent's own
    /// cap, [`crate::teleop::TeleopLimits`], is never exceeded).
    pub teleop_max_v: f64,
    /// Top |ω| of a teleoperated robot [rad/s]. Default 0.8.
    pub teleop_max_omega: f64,
}

/// Some of the settings, to change (`PATCH /api/v1/robots/{id}`); the rest
/// keep their values.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SettingsPatch {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtk_hold_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_tolerance_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_tolerance_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_timeout_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gnss_timeout_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_battery: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_disk_free_mb: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teleop_max_v: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teleop_max_omega: Option<f64>,
}

impl SettingsPatch {
    /// The fields it sets, by name.
    pub fn fields(&self) -> serde_json::Map<String, serde_json::Value> {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => Default::default(),
        }
    }
}

impl Default for RobotSettings {
    fn default() -> Self {
        Self {
            rtk_hold_s: 5.0,
            start_tolerance_m: 0.5,
            start_tolerance_deg: 15.0,
            sensor_timeout_s: 0.5,
            gnss_timeout_s: 1.0,
            min_battery: 0.2,
            min_disk_free_mb: 100.0,
            teleop_max_v: 0.6,
            teleop_max_omega: 0.8,
        }
    }
}

fn at_most(name: &str, v: f64, max: f64, unit: &str) -> Result<(), ParamError> {
    if finite(name, v)? > max {
        return Err(ParamError::Invalid { name: name.into(), message: format!("at most {max} {unit}, got {v}") });
    }
    Ok(())
}

impl RobotSettings {
    /// Every field in its range; the error names the first one that is not.
    pub fn check(&self) -> Result<(), ParamError> {
        non_negative("rtk_hold_s", self.rtk_hold_s)?;
        at_most("rtk_hold_s", self.rtk_hold_s, 600.0, "s")?;
        positive("start_tolerance_m", self.start_tolerance_m)?;
        at_most("start_tolerance_m", self.start_tolerance_m, 50.0, "m")?;
        positive("start_tolerance_deg", self.start_tolerance_deg)?;
        at_most("start_tolerance_deg", self.start_tolerance_deg, 180.0, "°")?;
        positive("sensor_timeout_s", self.sensor_timeout_s)?;
        at_most("sensor_timeout_s", self.sensor_timeout_s, 60.0, "s")?;
        positive("gnss_timeout_s", self.gnss_timeout_s)?;
        at_most("gnss_timeout_s", self.gnss_timeout_s, 60.0, "s")?;
        non_negative("min_battery", self.min_battery)?;
        at_most("min_battery", self.min_battery, 1.0, "(a fraction of full charge)")?;
        non_negative("min_disk_free_mb", self.min_disk_free_mb)?;
        at_most("min_disk_free_mb", self.min_disk_free_mb, 1.0e7, "MB")?;
        positive("teleop_max_v", self.teleop_max_v)?;
        at_most("teleop_max_v", self.teleop_max_v, 2.0, "m/s")?;
        positive("teleop_max_omega", self.teleop_max_omega)?;
        at_most("teleop_max_omega", self.teleop_max_omega, 3.0, "rad/s")?;
        Ok(())
    }

    /// These settings with the fields of `patch` (a JSON object of some of
    /// them) replaced, checked; an unknown field or a wrong type is named.
    pub fn patched(&self, patch: &serde_json::Map<String, serde_json::Value>) -> Result<Self, ParamError> {
        let mut v = serde_json::to_value(self).map_err(|e| ParamError::Invalid { name: "settings".into(), message: e.to_string() })?;
        for (k, val) in patch {
            let Some(slot) = v.get_mut(k) else {
                return Err(ParamError::Invalid { name: k.clone(), message: format!("unknown setting; expected one of {}", Self::NAMES.join(", ")) });
            };
            if !val.is_number() {
                return Err(ParamError::Invalid { name: k.clone(), message: format!("expected a number, got {val}") });
            }
            *slot = val.clone();
        }
        let s: Self = serde_json::from_value(v).map_err(|e| ParamError::Invalid { name: "settings".into(), message: e.to_string() })?;
        s.check()?;
        Ok(s)
    }

    /// These settings with `patch` applied, checked.
    pub fn apply(&self, patch: &SettingsPatch) -> Result<Self, ParamError> {
        self.patched(&patch.fields())
    }

    /// The fields' names, as the API spells them.
    pub const NAMES: [&'static str; 9] = [
        "rtk_hold_s",
        "start_tolerance_m",
        "start_tolerance_deg",
        "sensor_timeout_s",
        "gnss_timeout_s",
        "min_battery",
        "min_disk_free_mb",
        "teleop_max_v",
        "teleop_max_omega",
    ];
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn patch(v: serde_json::Value) -> Result<RobotSettings, ParamError> {
        RobotSettings::default().patched(v.as_object().unwrap())
    }

    #[test]
    fn the_defaults_pass_and_every_bad_field_is_named() {
        assert!(RobotSettings::default().check().is_ok());
        assert_eq!(serde_json::to_value(RobotSettings::default()).unwrap().as_object().unwrap().len(), RobotSettings::NAMES.len());
        assert_eq!(patch(json!({"start_tolerance_m": 1.5})).unwrap().start_tolerance_m, 1.5);
        let typed = SettingsPatch { rtk_hold_s: Some(2.0), ..Default::default() };
        assert_eq!(RobotSettings::default().apply(&typed).unwrap(), RobotSettings { rtk_hold_s: 2.0, ..Default::default() });
        let bad = SettingsPatch { start_tolerance_deg: Some(f64::NAN), ..Default::default() };
        assert!(RobotSettings::default().apply(&bad).unwrap_err().to_string().contains("`start_tolerance_deg`"));
        for (body, field) in [
            (json!({"start_tolerance_m": 0.0}), "start_tolerance_m"),
            (json!({"start_tolerance_deg": 200.0}), "start_tolerance_deg"),
            (json!({"rtk_hold_s": -1.0}), "rtk_hold_s"),
            (json!({"min_battery": 1.5}), "min_battery"),
            (json!({"teleop_max_v": 0.0}), "teleop_max_v"),
            (json!({"teleop_max_omega": 9.0}), "teleop_max_omega"),
            (json!({"gnss_timeout_s": "1"}), "gnss_timeout_s"),
            (json!({"start_tolerance": 1.0}), "start_tolerance"),
        ] {
            let e = patch(body.clone()).unwrap_err().to_string();
            assert!(e.contains(&format!("`{field}`")), "{body}: {e}");
        }
    }
}
