//! The health probe: reads what [`crate::health::Health`] reports from
//! this computer (`/proc/loadavg`, `/proc/meminfo`, `statvfs` of the spool's
//! file system, the spool's files), the link's round trip, and the battery
//! (the ROS 2 base's `/battery_state`, or the simulated pack drained by the
//! commands the robot is given).

use crate::health::{parse_loadavg, parse_meminfo, Battery, Health};
use crate::sim::battery::SimBattery;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often the computer's readings are refreshed.
pub const REFRESH: Duration = Duration::from_secs(1);

/// Where the battery reading comes from.
#[derive(Clone)]
pub enum BatterySource {
    /// The simulated pack, in simulated seconds per wall second.
    Sim { pack: SimBattery, time_scale: f64 },
    /// The base's `/battery_state`, when it publishes one.
    Base(std::sync::Arc<dyn Fn() -> Option<Battery> + Send + Sync>),
}

impl std::fmt::Debug for BatterySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sim { pack, time_scale } => write!(f, "Sim({pack:?}, ×{time_scale})"),
            Self::Base(_) => f.write_str("Base(/battery_state)"),
        }
    }
}

/// The probe's state between readings.
#[derive(Debug)]
pub struct HealthProbe {
    spool_dir: Option<PathBuf>,
    battery: BatterySource,
    cores: f64,
    last: Health,
    refreshed: Option<Instant>,
    stepped: Instant,
}

/// Free bytes for an unprivileged user on `path`'s file system.
pub fn disk_free(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `s` a statvfs to fill.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut s) };
    (rc == 0).then(|| (s.f_bavail as u64).saturating_mul(s.f_frsize as u64))
}

/// The size of the spool's files [B].
fn spool_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map(|it| it.filter_map(Result::ok).filter_map(|e| e.metadata().ok()).filter(|m| m.is_file()).map(|m| m.len()).sum()).unwrap_or(0)
}

impl HealthProbe {
    pub fn new(spool_dir: Option<PathBuf>, battery: BatterySource) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
        Self { spool_dir, battery, cores, last: Health::default(), refreshed: None, stepped: Instant::now() }
    }

    /// A reading now: `spool_samples` waiting, the robot's command (v, ω)
    /// for the simulated pack, `rtt` the link's last round trip.
    pub fn sample(&mut self, spool_samples: usize, command: [f64; 2], rtt: Option<Duration>) -> Health {
        let now = Instant::now();
        if self.refreshed.is_none_or(|t| now.duration_since(t) >= REFRESH) {
            self.refreshed = Some(now);
            self.last.cpu_load = std::fs::read_to_string("/proc/loadavg").ok().as_deref().and_then(parse_loadavg).map(|l| l / self.cores);
            let mem = std::fs::read_to_string("/proc/meminfo").ok().as_deref().and_then(parse_meminfo);
            self.last.memory_used_bytes = mem.map(|m| m.0);
            self.last.memory_total_bytes = mem.map(|m| m.1);
            let dir = self.spool_dir.clone().unwrap_or_else(std::env::temp_dir);
            self.last.disk_free_bytes = disk_free(&dir);
            self.last.spool_bytes = self.spool_dir.as_deref().map_or(0, spool_bytes);
        }
        let wall = now.duration_since(self.stepped).as_secs_f64();
        self.stepped = now;
        self.last.battery = match &mut self.battery {
            BatterySource::Sim { pack, time_scale } => {
                pack.step(command[0], command[1], wall * *time_scale);
                Some(pack.reading())
            }
            BatterySource::Base(read) => read(),
        };
        self.last.spool_samples = spool_samples as u64;
        self.last.link_rtt_s = rtt.map(|d| d.as_secs_f64());
        self.last.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_measures_this_machine_and_the_spool() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("trial-1.jsonl"), vec![b'x'; 4096]).unwrap();
        let mut p = HealthProbe::new(Some(dir.path().to_path_buf()), BatterySource::Sim { pack: SimBattery::default(), time_scale: 1000.0 });
        let first = p.sample(7, [1.0, 0.0], Some(Duration::from_millis(12)));
        assert_eq!(first.spool_samples, 7);
        assert_eq!(first.spool_bytes, 4096);
        assert!(first.disk_free_bytes.is_some_and(|f| f > 0));
        assert!(first.cpu_load.is_some_and(|l| l >= 0.0));
        assert!(first.memory_used_bytes.unwrap() < first.memory_total_bytes.unwrap());
        assert_eq!(first.link_rtt_s, Some(0.012));
        std::thread::sleep(Duration::from_millis(50));
        let second = p.sample(0, [1.0, 0.0], None);
        assert!(second.battery.unwrap().percentage < first.battery.unwrap().percentage, "the pack drains while driving");
    }
}
