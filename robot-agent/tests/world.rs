//! The world of a trial is its path's orchard: a simulation on an orchard
//! at another latitude and longitude drives in that orchard's map frame,
//! and its simulated RTK-GNSS reports positions in that orchard.

use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::orchard::{GeoPoint, Orchard, Path, PathSpec};
use aros_agent::trial::{TrialConfig, TrialRunner};
use std::sync::Arc;

/// (lat, lon) of a GGA sentence, read independently of the agent's parser.
fn gga_lat_lon(s: &str) -> (f64, f64) {
    let f: Vec<&str> = s.split(',').collect();
    let dm = |v: &str, deg_digits: usize| v[..deg_digits].parse::<f64>().unwrap() + v[deg_digits..].parse::<f64>().unwrap() / 60.0;
    let lat = dm(f[2], 2) * if f[3] == "S" { -1.0 } else { 1.0 };
    let lon = dm(f[4], 3) * if f[5] == "W" { -1.0 } else { 1.0 };
    (lat, lon)
}

fn distance_m(a: (f64, f64), b: (f64, f64)) -> f64 {
    let r = 6_371_000.0;
    let (dlat, dlon) = ((b.0 - a.0).to_radians(), (b.1 - a.1).to_radians());
    r * (dlat.powi(2) + (dlon * a.0.to_radians().cos()).powi(2)).sqrt()
}

fn fixes_of(orchard: Orchard) -> Vec<(f64, f64)> {
    let path = Path::orchard(&orchard, &PathSpec { target_duration: 60.0, ..Default::default() });
    let cfg = TrialConfig { controller: ControllerParams::default_for(ControllerKind::Pd), orchard, ..Default::default() };
    let mut r = TrialRunner::new(cfg, Arc::new(path)).unwrap();
    let mut fixes = Vec::new();
    for k in 1..=30 {
        r.advance_to(k as f64);
        fixes.push(gga_lat_lon(r.last_gga().expect("a GGA sentence every 0.2 s")));
    }
    assert!(r.safety_stop().is_none(), "the robot drives its path: {:?}", r.safety_stop());
    fixes
}

#[test]
fn simulated_fixes_lie_in_the_paths_orchard() {
    let wageningen = GeoPoint { lat: 51.9851, lon: 5.6637 };
    let mut o = Orchard::simcoe();
    o.name = "Wageningen block".into();
    o.origin = Some(wageningen);
    for (lat, lon) in fixes_of(o) {
        let d = distance_m((wageningen.lat, wageningen.lon), (lat, lon));
        assert!(d < 60.0, "a fix {d:.0} m from the orchard's origin ({lat}, {lon})");
    }
    // The demo orchard stays where it is.
    let simcoe = GeoPoint::SIMCOE;
    assert!(fixes_of(Orchard::simcoe()).iter().all(|f| distance_m((simcoe.lat, simcoe.lon), *f) < 60.0));
}

/// A world whose wheel odometry falls silent at `silent_from` [s], and which
/// keeps every command it was given: the simulator underneath, the fault on top.
struct SilentOdometry {
    inner: aros_agent::world::SimWorld,
    silent_from: f64,
    commands: Vec<(f64, aros_agent::geometry::Twist)>,
}

impl aros_agent::motors::Motors for SilentOdometry {
    fn command(&mut self, cmd: aros_agent::geometry::Twist) {
        use aros_agent::world::World;
        self.commands.push((self.inner.now(), cmd));
        self.inner.command(cmd);
    }
    fn odometry(&mut self, t: f64) -> Option<aros_agent::geometry::Twist> {
        let o = self.inner.odometry(t);
        if t < self.silent_from {
            o
        } else {
            None
        }
    }
}

impl aros_agent::world::Sensors for SilentOdometry {
    fn imu(&mut self, dt: f64) -> Option<aros_agent::sensors::imu::ImuSample> {
        self.inner.imu(dt)
    }
    fn gnss(&mut self) -> Option<aros_agent::sensors::gnss::GnssReading> {
        self.inner.gnss()
    }
    fn sensor_fault(&self, timeout_s: f64) -> Option<aros_agent::world::SensorFault> {
        use aros_agent::world::World;
        (self.inner.now() > self.silent_from + timeout_s).then_some(aros_agent::world::SensorFault::OdometrySilent)
    }
}

impl aros_agent::world::World for SilentOdometry {
    fn now(&self) -> f64 {
        self.inner.now()
    }
    fn advance_to(&mut self, t: f64) {
        self.inner.advance_to(t)
    }
}

/// A sensor that falls silent stops the trial within a motor period of
/// its timeout, and every command from then on is zero.
#[test]
fn a_silent_sensor_is_a_safety_stop_with_zero_commands() {
    use aros_agent::trial::{sim_world, SafetyStop};
    let orchard = Orchard::simcoe();
    let path = Path::orchard(&orchard, &PathSpec { target_duration: 60.0, ..Default::default() });
    let cfg = TrialConfig { controller: ControllerParams::default_for(ControllerKind::Nmpc), orchard, ..Default::default() };
    let world = SilentOdometry { inner: sim_world(&cfg, &path), silent_from: 10.0, commands: Vec::new() };
    let mut r = TrialRunner::with_world(cfg, Arc::new(path), world).unwrap();
    r.advance_to(20.0);
    assert_eq!(r.safety_stop(), Some(SafetyStop::Sensor(aros_agent::world::SensorFault::OdometrySilent)));
    let first_stop = r.records().iter().find(|k| k.t > 10.0 && k.command == aros_agent::geometry::Twist::ZERO).expect("a zero command").t;
    assert!(first_stop <= 10.5 + 0.04 + 1e-9, "stopped at {first_stop} s; silent from 10 s, timeout 0.5 s");
    assert!(r.records().iter().filter(|k| k.t >= first_stop).all(|k| k.command == aros_agent::geometry::Twist::ZERO));
    assert!(r.records().iter().filter(|k| k.t < 10.0 && k.t > 2.0).any(|k| k.command.v > 0.1), "it drove before the fault");
}
