//! A robot's health, as its agent reports it in every live status, and
//! the thresholds that make a warning: the computer (CPU load, memory), the
//! spool (its backlog and the free disk under it), the link (round trip),
//! and the battery (`sensor_msgs/msg/BatteryState` from the base, or the
//! simulated robot's pack, [`crate::sim::battery`]).
//!
//! Pure: the readings come from [`crate::agent::health`], the warnings from
//! [`warnings`], which the server applies to every status it takes, so one
//! set of thresholds holds for the whole fleet.

use serde::{Deserialize, Serialize};

/// One health reading. Every field is optional on the wire: an agent
/// reports what it can measure.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Health {
    /// The 1-minute load average divided by the cores: 1 is every core busy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_load: Option<f64>,
    /// Memory in use [B] (total less available).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_used_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_total_bytes: Option<u64>,
    /// Samples in the spool that the server has not acknowledged.
    #[serde(default)]
    pub spool_samples: u64,
    /// The spool's files on disk [B].
    #[serde(default)]
    pub spool_bytes: u64,
    /// Free space on the spool's file system [B] (for an unprivileged user).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disk_free_bytes: Option<u64>,
    /// The link's last WebSocket ping–pong round trip [s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_rtt_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub battery: Option<Battery>,
    /// The thresholds this reading crosses (set by the server).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<HealthWarning>,
}

/// The battery, as `sensor_msgs/msg/BatteryState` gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Battery {
    /// State of charge, 0 to 1 (BatteryState `percentage`; none when the
    /// base does not know it, NaN in the message).
    pub percentage: Option<f64>,
    /// [V]
    pub voltage: Option<f64>,
    /// [A], negative while discharging (BatteryState `current`).
    pub current: Option<f64>,
    /// Whether it is charging (`power_supply_status` CHARGING).
    pub charging: bool,
}

/// A threshold crossed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum HealthWarning {
    /// Below [`Thresholds::battery_low`] and not charging.
    BatteryLow,
    /// Less than [`Thresholds::disk_free_bytes`] free under the spool.
    DiskLow,
    /// More than [`Thresholds::spool_samples`] samples waiting for the server.
    SpoolBacklog,
    /// A round trip over [`Thresholds::link_rtt_s`].
    LinkSlow,
}

impl HealthWarning {
    /// What it means, for the audit log and the Fleet page.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::BatteryLow => "battery low",
            Self::DiskLow => "little disk left for the spool",
            Self::SpoolBacklog => "telemetry backlog in the spool",
            Self::LinkSlow => "slow link",
        }
    }
}

/// When a reading warns. The defaults: battery under 20 %, under 1 GiB
/// free, over 12 500 samples waiting (500 s of a trial at 25 Hz), a round
/// trip over 1 s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub battery_low: f64,
    pub disk_free_bytes: u64,
    pub spool_samples: u64,
    pub link_rtt_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self { battery_low: 0.2, disk_free_bytes: 1 << 30, spool_samples: 12_500, link_rtt_s: 1.0 }
    }
}

/// The thresholds `h` crosses, in a fixed order.
pub fn warnings(h: &Health, t: &Thresholds) -> Vec<HealthWarning> {
    let mut w = Vec::new();
    if h.battery.is_some_and(|b| b.percentage.is_some_and(|p| p < t.battery_low) && !b.charging) {
        w.push(HealthWarning::BatteryLow);
    }
    if h.disk_free_bytes.is_some_and(|f| f < t.disk_free_bytes) {
        w.push(HealthWarning::DiskLow);
    }
    if h.spool_samples > t.spool_samples {
        w.push(HealthWarning::SpoolBacklog);
    }
    if h.link_rtt_s.is_some_and(|r| r > t.link_rtt_s) {
        w.push(HealthWarning::LinkSlow);
    }
    w
}

/// The 1-minute load average from `/proc/loadavg`'s text.
pub fn parse_loadavg(text: &str) -> Option<f64> {
    text.split_whitespace().next()?.parse().ok().filter(|l: &f64| l.is_finite() && *l >= 0.0)
}

/// (used, total) [B] from `/proc/meminfo`'s text: total less available.
pub fn parse_meminfo(text: &str) -> Option<(u64, u64)> {
    let field = |name: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(name))?;
        let kib: u64 = line[name.len()..].trim().trim_end_matches("kB").trim().parse().ok()?;
        kib.checked_mul(1024)
    };
    let total = field("MemTotal:")?;
    let available = field("MemAvailable:")?;
    Some((total.saturating_sub(available), total))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_warn_as_documented() {
        let t = Thresholds::default();
        assert!(warnings(&Health::default(), &t).is_empty(), "nothing measured, nothing warned");
        let battery = |p: f64, charging: bool| Some(Battery { percentage: p.is_finite().then_some(p), voltage: Some(48.0), current: Some(-5.0), charging });
        let h = Health { battery: battery(0.15, false), disk_free_bytes: Some(100 << 20), spool_samples: 20_000, link_rtt_s: Some(1.5), ..Default::default() };
        assert_eq!(warnings(&h, &t), [HealthWarning::BatteryLow, HealthWarning::DiskLow, HealthWarning::SpoolBacklog, HealthWarning::LinkSlow]);
        let h = Health { battery: battery(0.15, true), disk_free_bytes: Some(2 << 30), spool_samples: 12_500, link_rtt_s: Some(0.02), ..Default::default() };
        assert!(warnings(&h, &t).is_empty(), "charging, enough disk, at the backlog limit, fast link");
        let h = Health { battery: battery(f64::NAN, false), ..Default::default() };
        assert!(warnings(&h, &t).is_empty(), "an unknown charge (BatteryState NaN) does not warn");
        assert_eq!(h.battery.unwrap().percentage, None);
    }

    #[test]
    fn proc_files_parse() {
        assert_eq!(parse_loadavg("0.52 0.58 0.59 1/389 12345\n"), Some(0.52));
        assert_eq!(parse_loadavg(""), None);
        let meminfo = "MemTotal:       16318580 kB\nMemFree:         1234567 kB\nMemAvailable:   12000000 kB\n";
        assert_eq!(parse_meminfo(meminfo), Some(((16318580 - 12000000) * 1024, 16318580 * 1024)));
        assert_eq!(parse_meminfo("MemTotal: x kB\n"), None);
    }
}
