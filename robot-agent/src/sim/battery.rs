//! The simulated robot's battery: a 48 V, 20 Ah pack (960 Wh) drained by
//! the computer and sensors at rest and by the drive in proportion to the
//! commanded speeds. It is a bookkeeping model for health reporting, not
//! the plant's power train: P = P_idle + k_v·|v| + k_ω·|ω|, with
//! P_idle = 40 W, k_v = 300 W per m/s and k_ω = 100 W per rad/s (a 1538 s
//! trial at 0.5 m/s straight takes 8.5 % of the pack). Voltage falls linearly
//! from 54.6 V full to 42 V empty; current is P / V, negative (discharging).

use crate::health::Battery;

/// The pack's energy [J].
pub const CAPACITY_J: f64 = 48.0 * 20.0 * 3600.0;
/// Draw at rest [W].
pub const IDLE_W: f64 = 40.0;
/// Draw per m/s of |v| [W·s/m].
pub const PER_V: f64 = 300.0;
/// Draw per rad/s of |ω| [W·s/rad].
pub const PER_OMEGA: f64 = 100.0;

/// The simulated pack's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBattery {
    /// Energy left [J].
    pub energy_j: f64,
    /// The last step's draw [W].
    pub power_w: f64,
}

impl Default for SimBattery {
    fn default() -> Self {
        Self { energy_j: CAPACITY_J, power_w: IDLE_W }
    }
}

impl SimBattery {
    /// Drains `dt` simulated seconds at the command (v [m/s], ω [rad/s]).
    pub fn step(&mut self, v: f64, omega: f64, dt: f64) {
        let (v, omega, dt) = (finite(v), finite(omega), finite(dt).max(0.0));
        self.power_w = IDLE_W + PER_V * v.abs() + PER_OMEGA * omega.abs();
        self.energy_j = (self.energy_j - self.power_w * dt).max(0.0);
    }

    /// As `sensor_msgs/msg/BatteryState` would report it.
    pub fn reading(&self) -> Battery {
        let soc = (self.energy_j / CAPACITY_J).clamp(0.0, 1.0);
        let voltage = 42.0 + 12.6 * soc;
        Battery { percentage: Some(soc), voltage: Some(voltage), current: Some(-self.power_w / voltage), charging: false }
    }
}

fn finite(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pack_drains_with_the_drive_and_never_below_empty() {
        let mut idle = SimBattery::default();
        let mut driving = SimBattery::default();
        for _ in 0..1538 {
            idle.step(0.0, 0.0, 1.0);
            driving.step(0.5, 0.1, 1.0);
        }
        let (i, d) = (idle.reading(), driving.reading());
        // Oracle: the energy by hand, (40 + 150 + 10) W × 1538 s of 960 Wh.
        let (ip, dp) = (i.percentage.unwrap(), d.percentage.unwrap());
        assert!((1.0 - dp - 200.0 * 1538.0 / CAPACITY_J).abs() < 1e-9, "{d:?}");
        assert!(dp < ip && ip < 1.0);
        assert!(d.current.unwrap() < 0.0 && d.voltage.unwrap() < 54.6);
        let mut b = SimBattery::default();
        b.step(f64::NAN, f64::INFINITY, 1e9);
        assert_eq!(b.reading().percentage, Some(0.0));
        assert!(b.reading().voltage.unwrap().is_finite());
    }
}
