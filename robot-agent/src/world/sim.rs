//! `SimWorld`: the mock robot. Today's plant (dynamic or ICR) on its
//! terrain behind [`Motors`], the UM7-like IMU and the RTK receiver (NMEA
//! GGA at 5 Hz, in the orchard's frame) behind [`Sensors`], and a simulated
//! clock that advances the physics at 1 kHz. Deterministic for a seed.

use super::{GroundTruth, Sensors, World};
use crate::geometry::{Pose, Twist};
use crate::motors::{Motors, SimMotors};
use crate::sensors::gnss::{GnssObservation, GnssReading, GnssReceiver, LocalFrame};
use crate::sensors::imu::{ImuModel, ImuSample};
use crate::sim::{PlantKind, PlatformParams, Terrain};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// GNSS epochs every 200 ms, 100 ms into each period.
const GNSS_PERIOD_MS: u64 = 200;
const GNSS_PHASE_MS: u64 = 100;

pub struct SimWorld {
    motors: SimMotors,
    imu: ImuModel,
    gnss: GnssReceiver,
    rng: ChaCha8Rng,
    /// Physics steps (ms) done.
    k: u64,
    pending_gga: Option<(f64, String)>,
    last_gga: Option<String>,
    /// Transport delay of motor commands [ms], and the commands sent but
    /// not yet acted on, with the step they act at.
    command_delay_ms: u64,
    in_transit: std::collections::VecDeque<(u64, Twist)>,
    /// The wheels are held (a parked robot): physics is not integrated
    /// until the next command.
    held: bool,
    /// The sensors' messages and the commands, when recorded.
    inputs: Option<crate::raw_input::SimInputs>,
}

impl SimWorld {
    /// The robot at `start` on `terrain`; its wheel odometry assumes the
    /// effective track `odometry_track` [m].
    pub fn new(seed: u64, plant: PlantKind, platform: PlatformParams, start: Pose, terrain: Terrain, frame: LocalFrame, odometry_track: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let imu = ImuModel::new(&mut rng);
        let motors = SimMotors::new(plant, platform, start, terrain, odometry_track);
        let mut w = Self {
            motors,
            imu,
            gnss: GnssReceiver::new(frame),
            rng,
            k: 0,
            pending_gga: None,
            last_gga: None,
            command_delay_ms: 0,
            in_transit: std::collections::VecDeque::new(),
            held: false,
            inputs: None,
        };
        w.epoch();
        w
    }

    /// The receiver's RTK-fixed noise σ [m] and mean time in fixed [s].
    pub fn set_gnss_noise(&mut self, fixed_sigma: f64, fixed_mean_s: f64) {
        self.gnss.fixed_sigma = fixed_sigma;
        self.gnss.fixed_mean_s = fixed_mean_s;
    }

    /// The IMU's gyro white noise σ [rad/s] and its yaw's magnetic error σ [rad].
    pub fn set_imu_noise(&mut self, gyro_noise: f64, yaw_error_sigma: f64) {
        self.imu.gyro_noise = gyro_noise;
        self.imu.yaw_error_sigma = yaw_error_sigma;
    }

    /// Schedules GNSS outages (none when `length_s` is 0).
    pub fn set_gnss_outages(&mut self, length_s: f64, every_s: f64) {
        self.gnss.outages = (length_s > 0.0).then_some(crate::sensors::gnss::Outages { length_s, every_s });
    }

    /// Motor commands act `delay_s` after they are sent (rounded to the
    /// 1 ms physics step; 0 is at once).
    pub fn set_command_delay(&mut self, delay_s: f64) {
        self.command_delay_ms = (delay_s * 1000.0).round().max(0.0) as u64;
    }

    /// Parks the robot: its wheels are held and it stands exactly where it
    /// is (the plant has no static friction, and would creep on a slope)
    /// until the next command, while the clock and the sensors run on.
    pub fn hold(&mut self) {
        self.held = true;
    }

    /// The receiver's sentence at this instant, if one is due.
    fn epoch(&mut self) {
        if self.k % GNSS_PERIOD_MS == GNSS_PHASE_MS {
            let t = self.k as f64 * 1e-3;
            let s = self.motors.truth().pose;
            let gga = self.gnss.epoch(t, s.x, s.y, &mut self.rng);
            self.last_gga = Some(gga.clone());
            self.pending_gga = Some((t, gga));
        }
    }

    /// The last GGA sentence the receiver produced.
    pub fn last_gga(&self) -> Option<&str> {
        self.last_gga.as_deref()
    }
}

impl Motors for SimWorld {
    fn command(&mut self, cmd: Twist) {
        // Acted on before the next physics step, after the delay.
        self.held = false;
        self.in_transit.push_back((self.k + self.command_delay_ms, cmd));
        let now = self.now();
        if let Some(r) = &mut self.inputs {
            r.command(now, cmd);
        }
    }
    fn odometry(&mut self, t: f64) -> Option<crate::geometry::Twist> {
        let o = self.motors.odometry(t);
        if let (Some(r), Some(w)) = (&mut self.inputs, o) {
            r.odometry(self.k as f64 * 1e-3, w);
        }
        o
    }
}

impl Sensors for SimWorld {
    fn imu(&mut self, dt: f64) -> Option<ImuSample> {
        let truth = *self.motors.truth();
        let s = self.imu.sample(truth.pose.theta, truth.omega, dt, &mut self.rng);
        if let Some(r) = &mut self.inputs {
            r.imu(self.k as f64 * 1e-3, s);
        }
        Some(s)
    }
    fn gnss(&mut self) -> Option<GnssReading> {
        let g = self.pending_gga.take().map(|(t, s)| GnssReading { t, observation: GnssObservation::Gga(s) });
        if let (Some(r), Some(g)) = (&mut self.inputs, &g) {
            r.gnss(self.k as f64 * 1e-3, g);
        }
        g
    }
}

impl World for SimWorld {
    fn now(&self) -> f64 {
        self.k as f64 * 1e-3
    }
    fn park(&mut self) {
        self.hold();
    }
    fn record_inputs(&mut self) {
        self.inputs.get_or_insert_with(Default::default);
    }
    fn take_inputs(&mut self) -> Vec<crate::raw_input::RawInput> {
        self.inputs.as_mut().map(|r| r.take()).unwrap_or_default()
    }
    fn advance_to(&mut self, t: f64) {
        let k_end = (t * 1000.0).round() as u64;
        while self.k < k_end {
            while let Some(&(due, cmd)) = self.in_transit.front() {
                if due > self.k {
                    break;
                }
                self.motors.command(cmd);
                self.in_transit.pop_front();
            }
            if !self.held {
                self.motors.advance(1e-3);
            }
            self.k += 1;
            self.epoch();
        }
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        let s = self.motors.truth();
        Some(GroundTruth { pose: s.pose, twist: s.twist(), slip: s.slip })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::TerrainKind;

    fn world(delay_s: f64) -> SimWorld {
        let terrain = Terrain::orchard(TerrainKind::Firm, 1, (-10.0, 10.0, -10.0, 10.0));
        let mut w = SimWorld::new(1, PlantKind::Dynamic, PlatformParams::default(), Pose::default(), terrain, LocalFrame::new(44.4, -79.7), 0.99);
        w.set_command_delay(delay_s);
        w
    }

    #[test]
    fn a_delayed_command_acts_only_after_its_delay() {
        let (mut now, mut late) = (world(0.0), world(0.1));
        for w in [&mut now, &mut late] {
            w.command(Twist::new(0.5, 0.0));
            w.advance_to(0.099);
        }
        let speed = |w: &SimWorld| w.ground_truth().unwrap().twist.v;
        assert!(speed(&now) > 0.05, "undelayed: {}", speed(&now));
        assert_eq!(speed(&late), 0.0, "the delayed command must not act before 0.1 s");
        late.advance_to(0.3);
        assert!(speed(&late) > 0.05, "the delayed command acts after 0.1 s: {}", speed(&late));
        // A stop is delayed the same way, and nothing is lost or reordered.
        late.command(Twist::ZERO);
        late.advance_to(3.0);
        assert!(speed(&late).abs() < 1e-3, "the stop arrived: {}", speed(&late));
    }
}
