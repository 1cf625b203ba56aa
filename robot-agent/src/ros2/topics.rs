//! The bridge's ROS 2 interface: its topic names, each remappable, and the
//! command's message type. Defaults follow REP-103/105 and what a
//! diff_drive_controller base offers:
//!
//! | direction | topic | type |
//! |---|---|---|
//! | publish | `/cmd_vel` | `geometry_msgs/msg/Twist`, or `TwistStamped` in `base_link` |
//! | subscribe | `/odom` | `nav_msgs/msg/Odometry` |
//! | subscribe | `/imu/data` | `sensor_msgs/msg/Imu` |
//! | subscribe | `/fix` | `sensor_msgs/msg/NavSatFix` |
//! | subscribe | `/battery_state` | `sensor_msgs/msg/BatteryState` (optional: health only) |
//! | publish | `/aros/odometry` | `nav_msgs/msg/Odometry`, `map` → `base_link` |
//!
//! Remaps use ROS's own syntax, `FROM:=TO` (`/odom:=/wheel/odometry`), from
//! flags or from a JSON file naming the topics by role
//! (`{"odom": "/wheel/odometry", "cmd_vel_stamped": true}`).

use serde::{Deserialize, Serialize};

/// The topics the bridge speaks, by role.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// The velocity command (published, reliable). Default `/cmd_vel`.
    pub cmd_vel: String,
    /// Publish `TwistStamped` (frame [`Topics::base_frame`]) instead of `Twist`,
    /// as ros2_control's diff_drive_controller expects from Jazzy on.
    pub cmd_vel_stamped: bool,
    /// Wheel odometry (subscribed, sensor-data QoS). Default `/odom`.
    pub odom: String,
    /// The IMU (subscribed, sensor-data QoS). Default `/imu/data`.
    pub imu: String,
    /// RTK-GNSS (subscribed, sensor-data QoS). Default `/fix`.
    pub fix: String,
    /// The base's battery (subscribed, sensor-data QoS; health only, a base
    /// that does not publish it is fine). Default `/battery_state`.
    pub battery: String,
    /// The agent's EKF estimate (published, reliable). Default `/aros/odometry`.
    pub estimate: String,
    /// The robot's body frame. Default `base_link`.
    pub base_frame: String,
    /// The estimate's frame. Default `map`.
    pub map_frame: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            cmd_vel: "/cmd_vel".into(),
            cmd_vel_stamped: false,
            odom: "/odom".into(),
            imu: "/imu/data".into(),
            fix: "/fix".into(),
            battery: "/battery_state".into(),
            estimate: "/aros/odometry".into(),
            base_frame: "base_link".into(),
            map_frame: "map".into(),
        }
    }
}

/// Why a topic setting was refused; each names what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopicError {
    #[error("remap `{0}`: expected FROM:=TO, e.g. /odom:=/wheel/odometry")]
    Syntax(String),
    #[error("remap `{remap}`: `{from}` is none of the bridge's topics ({known})")]
    Unknown { remap: String, from: String, known: String },
    #[error("{what}: `{name}` is not a valid ROS 2 topic name ({why})")]
    Name { what: String, name: String, why: &'static str },
    #[error("{what}: `{name}` is not a valid frame id (letters, digits and _ only, not starting with a digit)")]
    Frame { what: String, name: String },
    #[error("topic config {path}: {message}")]
    File { path: String, message: String },
}

/// Checks a fully qualified ROS 2 topic name (the rules of `rcl_validate_topic_name`
/// for absolute names): `/`-separated tokens of letters, digits and `_`,
/// none empty and none starting with a digit.
pub fn check_name(what: &str, name: &str) -> Result<(), TopicError> {
    let bad = |why| Err(TopicError::Name { what: what.into(), name: name.into(), why });
    let Some(rest) = name.strip_prefix('/') else { return bad("it must be absolute, starting with /") };
    if rest.is_empty() {
        return bad("it is empty");
    }
    if name.len() > 255 {
        return bad("it is longer than 255 characters");
    }
    for token in rest.split('/') {
        if token.is_empty() {
            return bad("it has an empty token (// or a trailing /)");
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return bad("only letters, digits, _ and / are allowed");
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return bad("a token starts with a digit");
        }
        if token.contains("__") {
            return bad("__ is reserved");
        }
    }
    Ok(())
}

fn check_frame(what: &str, name: &str) -> Result<(), TopicError> {
    let ok = !name.is_empty() && !name.starts_with(|c: char| c.is_ascii_digit()) && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(TopicError::Frame { what: what.into(), name: name.into() })
    }
}

impl Topics {
    /// The roles and their current names, for messages.
    fn roles_mut(&mut self) -> [(&'static str, &mut String); 6] {
        [
            ("cmd_vel", &mut self.cmd_vel),
            ("odom", &mut self.odom),
            ("imu", &mut self.imu),
            ("fix", &mut self.fix),
            ("battery", &mut self.battery),
            ("estimate", &mut self.estimate),
        ]
    }

    /// Reads a JSON topic file over the defaults.
    pub fn from_file(path: &std::path::Path) -> Result<Self, TopicError> {
        let ferr = |message: String| TopicError::File { path: path.display().to_string(), message };
        let text = std::fs::read_to_string(path).map_err(|e| ferr(e.to_string()))?;
        let t: Topics = serde_json::from_str(&text).map_err(|e| ferr(e.to_string()))?;
        t.check()?;
        Ok(t)
    }

    /// Applies one `FROM:=TO` remap. FROM is a current topic name (a
    /// default such as `/odom`, or what an earlier remap made it) or a role
    /// (`odom`).
    pub fn remap(&mut self, remap: &str) -> Result<(), TopicError> {
        let (from, to) = remap.split_once(":=").ok_or_else(|| TopicError::Syntax(remap.into()))?;
        let (from, to) = (from.trim(), to.trim());
        if from.is_empty() || to.is_empty() {
            return Err(TopicError::Syntax(remap.into()));
        }
        check_name(&format!("remap `{remap}`"), to)?;
        let known = self.roles_mut().iter().map(|(_, n)| n.to_string()).collect::<Vec<_>>().join(", ");
        let slot = self.roles_mut().into_iter().find(|(role, name)| *role == from || name.as_str() == from);
        match slot {
            Some((_, name)) => {
                *name = to.to_string();
                Ok(())
            }
            None => Err(TopicError::Unknown { remap: remap.into(), from: from.into(), known }),
        }
    }

    /// Every name valid, and no two roles on one topic.
    pub fn check(&self) -> Result<(), TopicError> {
        let mut t = self.clone();
        let roles = t.roles_mut();
        for (role, name) in &roles {
            check_name(&format!("topic `{role}`"), name)?;
        }
        for (i, (ra, a)) in roles.iter().enumerate() {
            if let Some((rb, _)) = roles[i + 1..].iter().find(|(_, b)| *b == *a) {
                return Err(TopicError::Name { what: format!("topics `{ra}` and `{rb}`"), name: a.to_string(), why: "two roles cannot share one topic" });
            }
        }
        check_frame("base_frame", &self.base_frame)?;
        check_frame("map_frame", &self.map_frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remaps_by_name_or_role_and_errors_name_the_fault() {
        let mut t = Topics::default();
        t.remap("/odom:=/wheel/odometry").unwrap();
        t.remap("imu:=/um7/imu").unwrap();
        t.remap("/wheel/odometry:=/base/odom").unwrap();
        assert_eq!((t.odom.as_str(), t.imu.as_str()), ("/base/odom", "/um7/imu"));
        assert!(matches!(t.remap("/odom/x"), Err(TopicError::Syntax(_))));
        let e = t.remap("/nope:=/x").unwrap_err().to_string();
        assert!(e.contains("/nope") && e.contains("/cmd_vel"), "{e}");
        let e = t.remap("/fix:=/gps//fix").unwrap_err().to_string();
        assert!(e.contains("/gps//fix") && e.contains("empty token"), "{e}");
        assert!(t.remap("/fix:=gps/fix").is_err(), "relative names are refused");
        assert!(t.remap("/fix:=/gps/2fix").is_err());
        t.remap("/fix:=/base/odom").unwrap();
        assert!(t.check().unwrap_err().to_string().contains("share"));
    }

    #[test]
    fn a_topic_file_overrides_the_defaults_and_unknown_keys_are_refused() {
        let dir = tempfile::Builder::new().prefix("aros-topics-").tempdir().unwrap();
        let f = dir.path().join("t.json");
        std::fs::write(&f, r#"{"odom": "/wheel/odometry", "cmd_vel_stamped": true}"#).unwrap();
        let t = Topics::from_file(&f).unwrap();
        assert_eq!((t.odom.as_str(), t.cmd_vel.as_str(), t.cmd_vel_stamped), ("/wheel/odometry", "/cmd_vel", true));
        std::fs::write(&f, r#"{"odometry": "/x"}"#).unwrap();
        assert!(Topics::from_file(&f).unwrap_err().to_string().contains("odometry"));
        std::fs::write(&f, r#"{"base_frame": "base link"}"#).unwrap();
        assert!(Topics::from_file(&f).unwrap_err().to_string().contains("base_frame"));
    }
}
