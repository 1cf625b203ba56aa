//! The trial runner: the agent's onboard loop over a [`World`].
//!
//! On a millisecond clock: motors commanded at 25 Hz; EKF at 14 Hz (wheel
//! odometry, IMU, and GNSS whenever a new observation arrived); the
//! controller at its own period on the latest estimate; safety at every
//! motor period. The loop visits only the milliseconds where something is
//! due ([`TrialRunner::next_event_time`]) and lets the world advance in
//! between: a simulated world integrates its physics at 1 kHz (GNSS at
//! 5 Hz), a real one waits for the wall clock. Every 25 Hz motor tick
//! records the estimate, reference, command, the last control step's
//! diagnostics and, from a simulator, ground truth. On a simulated world it
//! is deterministic for a seed and far faster than real time: nothing here
//! reads a clock except the controllers' solve-time diagnostics, which
//! never feed back.

use crate::control::{build, ControlStatus, Controller, ControllerParams, ParamError, Timing};
use crate::estimation::EkfParams;
use crate::geometry::{Pose, Twist};
use crate::localizer::Localizer;
use crate::metrics::{self, TrialMetrics};
use crate::orchard::{Orchard, Path, PathSpec, Segment};
use crate::reference::Trajectory;

use crate::sim::{PlantKind, PlatformParams, Terrain, TerrainKind};
use crate::world::{Clock, SensorFault, SimWorld, World};
use serde::{Deserialize, Serialize};

pub use crate::record::TickRecord;

/// Everything that defines a simulated trial.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct TrialConfig {
    pub controller: ControllerParams,
    pub seed: u64,
    pub terrain: TerrainKind,
    pub plant: PlantKind,
    pub orchard: Orchard,
    pub path: PathSpec,
    pub platform: PlatformParams,
    pub ekf: EkfParams,
    /// ICR expansion the odometry assumes for ω (effective track χ·B).
    pub odometry_chi: f64,
    /// Seconds simulated after the path ends.
    pub settle_s: f64,
    pub safety: SafetyParams,
    /// The world's disturbances (ground, patches, GNSS), see [`crate::sim::disturbance`].
    pub disturbance: crate::sim::disturbance::Disturbance,
}

impl Default for TrialConfig {
    fn default() -> Self {
        Self {
            controller: ControllerParams::default_for(crate::control::ControllerKind::Pd),
            seed: 1,
            terrain: TerrainKind::Soft,
            plant: PlantKind::Dynamic,
            orchard: Orchard::simcoe(),
            path: PathSpec::default(),
            platform: PlatformParams::default(),
            ekf: EkfParams::default(),
            odometry_chi: 1.5,
            settle_s: 5.0,
            safety: SafetyParams::default(),
            disturbance: Default::default(),
        }
    }
}

/// A finished trial.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialResult {
    pub controller: String,
    pub seed: u64,
    pub records: Vec<TickRecord>,
    pub metrics: TrialMetrics,
    /// Why the robot stopped itself before the end, if it did.
    #[serde(default)]
    pub stop: Option<SafetyStop>,
}

/// Control period T [s] and record period [s].
/// The motor and recording period [s] (25 Hz).
pub const MOTOR_DT: f64 = crate::control::MOTOR_PERIOD_S;
pub const EKF_RATE_HZ: f64 = 14.0;

/// The EKF's estimate at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// EKF ticks run so far.
    pub ticks: u64,
    /// In `map`.
    pub pose: Pose,
    /// In the body frame.
    pub twist: Twist,
    /// Position variance (mean of x and y) [m²] and yaw variance [rad²].
    pub var_xy: f64,
    pub var_yaw: f64,
}

/// Why the agent stopped the robot on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyStop {
    /// The latching e-stop.
    Estop,
    /// No controller command for longer than the watchdog timeout.
    Watchdog,
    /// The estimate left the geofence.
    Geofence,
    /// No GNSS fix for longer than the allowed outage.
    GnssLoss,
    /// A sensor (wheel odometry or IMU) fell silent for longer than
    /// [`SafetyParams::sensor_timeout_s`].
    Sensor(SensorFault),
}

impl SafetyStop {
    /// Its kind, one word (a metric's label): `estop`, `watchdog`,
    /// `geofence`, `gnss_loss`, `sensor`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Estop => "estop",
            Self::Watchdog => "watchdog",
            Self::Geofence => "geofence",
            Self::GnssLoss => "gnss_loss",
            Self::Sensor(_) => "sensor",
        }
    }
}

impl std::fmt::Display for SafetyStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Estop => "e-stop",
            Self::Watchdog => "command watchdog (no controller command within the timeout)",
            Self::Geofence => "geofence (the estimate left the orchard's fence)",
            Self::GnssLoss => "GNSS loss (no fix for longer than the allowed outage)",
            Self::Sensor(s) => return write!(f, "sensor timeout ({s})"),
        })
    }
}

/// Onboard safety settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SafetyParams {
    /// Motors are zeroed when the last command is older than this [s]
    /// (like ros2_control's `cmd_vel_timeout`). Default 0.5.
    pub watchdog_s: f64,
    /// Margin around the orchard's trees [m]. Default 6.
    pub geofence_margin_m: f64,
    /// Longest tolerated GNSS outage (fix quality 0) [s]. Default 60.
    pub gnss_loss_s: f64,
    /// Longest tolerated silence of wheel odometry or the IMU [s] (a real
    /// base's `/odom` and `/imu/data`). Default 0.5.
    pub sensor_timeout_s: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self { watchdog_s: 0.5, geofence_margin_m: 6.0, gnss_loss_s: 60.0, sensor_timeout_s: 0.5 }
    }
}

/// A trial in progress, advanced by whoever owns the clock: [`run_trial_on`]
/// as fast as it can, the agent's link loop at a time scale.
pub struct TrialRunner<W: World = SimWorld> {
    cfg: TrialConfig,
    path: std::sync::Arc<Path>,
    controller: Box<dyn Controller>,
    /// The controller's period and window, and the period in physics steps (ms).
    timing: Timing,
    period_ms: u64,
    world: W,
    /// The EKF and its measurements.
    loc: Localizer,
    fence: (f64, f64, f64, f64),
    k: u64,
    steps: u64,
    command: Twist,
    last_command_t: f64,
    last_out: Option<crate::control::ControlOutput>,
    control_ran: bool,
    estop: bool,
    stall_controller: bool,
    stopped: Option<SafetyStop>,
    records: Vec<TickRecord>,
    /// Whether the raw record is kept, and each record's inputs (by the
    /// record's index) not yet taken ([`TrialRunner::take_inputs`]).
    recording_inputs: bool,
    inputs: Vec<(usize, Vec<crate::raw_input::RawInput>)>,
}

/// The mock robot of `cfg` at the start of `path`: plant, terrain over the
/// orchard, sensors and a simulated clock, in the orchard's frame.
pub fn sim_world(cfg: &TrialConfig, path: &Path) -> SimWorld {
    sim_world_at(cfg, path.samples[0].pose())
}

/// The mock robot of `cfg`, standing at `start`.
pub fn sim_world_at(cfg: &TrialConfig, start: Pose) -> SimWorld {
    let (x0, x1, y0, y1) = cfg.orchard.extent();
    let terrain = Terrain::orchard_with(cfg.terrain, cfg.seed, (x0 - 5.0, x1 + 5.0, y0 - 5.0, y1 + 5.0), &cfg.disturbance);
    let track = cfg.odometry_chi * cfg.platform.track;
    let platform = PlatformParams { motor_tau: cfg.platform.motor_tau * cfg.disturbance.actuator_lag, ..cfg.platform.clone() };
    let mut w = SimWorld::new(cfg.seed, cfg.plant, platform, start, terrain, cfg.orchard.frame(), track);
    w.set_gnss_noise(cfg.disturbance.gnss_fixed_sigma, cfg.disturbance.gnss_fixed_mean_s);
    w.set_gnss_outages(cfg.disturbance.gnss_outage_s, cfg.disturbance.gnss_outage_every_s);
    w.set_command_delay(cfg.disturbance.command_delay_s);
    w.set_imu_noise(cfg.disturbance.imu_gyro_noise, cfg.disturbance.imu_yaw_error_deg.to_radians());
    w
}

impl TrialRunner<SimWorld> {
    /// A trial against the mock robot ([`sim_world`]).
    pub fn new(cfg: TrialConfig, path: std::sync::Arc<Path>) -> Result<Self, ParamError> {
        let world = sim_world(&cfg, &path);
        Self::with_world(cfg, path, world)
    }

    /// The last NMEA GGA sentence of the simulated receiver.
    pub fn last_gga(&self) -> Option<&str> {
        self.world.last_gga()
    }
}

impl<W: World> TrialRunner<W> {
    /// The onboard loop of `cfg` on `path` in `world`, which is at time 0.
    pub fn with_world(cfg: TrialConfig, path: std::sync::Arc<Path>, world: W) -> Result<Self, ParamError> {
        let loc = Localizer::new(cfg.ekf.clone(), cfg.orchard.frame(), path.samples[0].pose());
        Self::with_localizer(cfg, path, world, loc)
    }

    /// The onboard loop of `cfg` on `path` in `world` (at time 0), its EKF
    /// starting from `loc` (the robot's estimate when the trial begins).
    pub fn with_localizer(cfg: TrialConfig, path: std::sync::Arc<Path>, world: W, loc: Localizer) -> Result<Self, ParamError> {
        let controller: Box<dyn Controller> = build(&cfg.controller)?;
        let timing = cfg.controller.timing();
        let period_ms = ((timing.period_s * 1000.0).round() as u64).max(1);
        let (x0, x1, y0, y1) = cfg.orchard.extent();
        let m = cfg.safety.geofence_margin_m;
        // The fence covers the trees and the path, plus the margin.
        let (mut fx0, mut fx1, mut fy0, mut fy1) = (x0, x1, y0, y1);
        for s in &path.samples {
            fx0 = fx0.min(s.x);
            fx1 = fx1.max(s.x);
            fy0 = fy0.min(s.y);
            fy1 = fy1.max(s.y);
        }
        let steps = ((path.duration() + cfg.settle_s) * 1000.0).round() as u64;
        Ok(Self {
            timing,
            period_ms,
            world,
            loc,
            fence: (fx0 - m, fx1 + m, fy0 - m, fy1 + m),
            k: 0,
            steps,
            command: Twist::ZERO,
            last_command_t: 0.0,
            last_out: None,
            control_ran: false,
            estop: false,
            stall_controller: false,
            stopped: None,
            records: Vec::with_capacity(steps as usize / 40 + 2),
            recording_inputs: false,
            inputs: Vec::new(),
            controller,
            cfg,
            path,
        })
    }

    /// The loop's time [s since the trial began].
    pub fn time(&self) -> f64 {
        self.k as f64 * 1e-3
    }

    /// The world's own time [s]: the loop's for a simulation, the wall
    /// clock's for a real robot (which moves on while the loop waits).
    pub fn world_time(&self) -> f64 {
        self.world.now()
    }

    /// Whose clock the world runs on.
    pub fn clock(&self) -> Clock {
        self.world.clock()
    }

    /// When the loop next has something to do [s]: an EKF tick, a control
    /// step or a motor tick.
    pub fn next_event_time(&self) -> f64 {
        self.next_event_k() as f64 * 1e-3
    }

    /// The first millisecond after `k` at which a measurement, a control
    /// step or a motor tick is due (the same predicates as [`Self::step_ms`]).
    fn next_event_k(&self) -> u64 {
        let k = self.k;
        let motor = (k / 40 + 1) * 40;
        let control = (k / self.period_ms + 1) * self.period_ms;
        motor.min(control).min(self.loc.next_tick_k(k))
    }

    /// Fraction of the trial done.
    pub fn progress(&self) -> f64 {
        self.k as f64 / self.steps.max(1) as f64
    }

    pub fn is_done(&self) -> bool {
        // After a stop, done once the wheels stand still (by odometry, not truth).
        self.k >= self.steps || self.stopped.is_some_and(|s| s != SafetyStop::Watchdog) && self.loc.odom_v().abs() < 1e-3
    }

    /// Latches the e-stop and commands zero at once; every motor tick from
    /// the next one on (≤ 40 ms) commands zero again.
    pub fn estop(&mut self) {
        self.estop = true;
        self.world.command(Twist::ZERO);
    }

    /// Releases the e-stop latch (the trial itself stays stopped).
    pub fn release(&mut self) {
        self.estop = false;
    }

    /// Makes the controller stop producing commands (watchdog tests).
    pub fn stall_controller(&mut self, stall: bool) {
        self.stall_controller = stall;
    }

    /// Why the robot was stopped, if it was.
    pub fn safety_stop(&self) -> Option<SafetyStop> {
        self.stopped
    }

    /// The EKF's pose predicted from its last 14 Hz tick to the current time.
    fn estimate_now(&self) -> Pose {
        self.loc.pose_at(self.k as f64 * 1e-3)
    }

    /// The EKF's state at its last 14 Hz tick, and how many ticks it has run
    /// (to publish each once).
    pub fn estimate(&self) -> Estimate {
        self.loc.estimate()
    }

    /// The latest estimate and fix quality (for live status).
    pub fn live(&self) -> (Pose, u8) {
        (self.estimate_now(), self.loc.fix())
    }

    /// What the robot senses now.
    pub fn sensing(&self) -> crate::localizer::Sensing {
        self.loc.sensing(self.time())
    }

    /// The localizer, to carry the robot's estimate past the trial.
    pub fn localizer(&self) -> &Localizer {
        &self.loc
    }

    /// The simulator's truth now (None for a real robot).
    pub fn ground_truth(&self) -> Option<crate::world::GroundTruth> {
        self.world.ground_truth()
    }

    pub fn records(&self) -> &[TickRecord] {
        &self.records
    }

    /// Keeps the raw record from now on: every message the loop consumes
    /// and every command it sends, each with the record of its tick.
    pub fn record_inputs(&mut self) {
        self.recording_inputs = true;
        self.world.record_inputs();
    }

    /// The raw inputs recorded since the last call, each with the index
    /// (in [`TrialRunner::records`]) of the record of its tick.
    pub fn take_inputs(&mut self) -> Vec<(usize, Vec<crate::raw_input::RawInput>)> {
        std::mem::take(&mut self.inputs)
    }

    /// Runs the loop to `t_end` (or the end of the trial): the events of
    /// each due millisecond, the world advanced in between.
    pub fn advance_to(&mut self, t_end: f64) {
        let k_end = ((t_end * 1000.0).round() as u64).min(self.steps);
        while self.k < k_end {
            self.step_ms();
            self.k = self.next_event_k().min(k_end);
            self.world.advance_to(self.k as f64 * 1e-3);
        }
    }

    /// What is due at millisecond `k` (the world is there): measurements in
    /// the order of their time of validity, then the controller at its
    /// period, then the motors at 25 Hz with safety.
    fn step_ms(&mut self) {
        let k = self.k;
        let t = k as f64 * 1e-3;
        self.loc.step(&mut self.world, t);
        if k.is_multiple_of(self.period_ms) && !self.stall_controller && self.stopped.is_none_or(|s| s == SafetyStop::Watchdog) {
            let window = self.path.window(t, self.timing.window, self.timing.period_s);
            let out = self.controller.step(t, &self.estimate_now(), &window);
            self.command = out.command;
            self.last_command_t = t;
            self.last_out = Some(out);
            self.control_ran = true;
            // The command is out; prepare the next step now, off its critical path.
            // The next step's time exactly as that tick will compute it, so
            // its window is bit-for-bit the prepared one.
            let next = (k + self.period_ms) as f64 * 1e-3;
            self.controller.prepare(&self.path.window(next, self.timing.window, self.timing.period_s));
        }
        if k.is_multiple_of(40) {
            // Safety, checked every motor period.
            let est = self.estimate_now();
            let (x0, x1, y0, y1) = self.fence;
            if self.estop {
                self.stopped.get_or_insert(SafetyStop::Estop);
            } else if !(x0..=x1).contains(&est.x) || !(y0..=y1).contains(&est.y) {
                self.stopped.get_or_insert(SafetyStop::Geofence);
            } else if let Some(f) = self.world.sensor_fault(self.cfg.safety.sensor_timeout_s) {
                self.stopped.get_or_insert(SafetyStop::Sensor(f));
            } else if t - self.loc.last_fix_t() > self.cfg.safety.gnss_loss_s {
                self.stopped.get_or_insert(SafetyStop::GnssLoss);
            } else if t - self.last_command_t > self.cfg.safety.watchdog_s {
                self.stopped.get_or_insert(SafetyStop::Watchdog);
            } else if self.stopped == Some(SafetyStop::Watchdog) {
                self.stopped = None; // commands flow again
            }
            let cmd = if self.stopped.is_some() { Twist::ZERO } else { self.command };
            self.world.command(cmd);
            // The simulator's truth goes into the record for the metrics; the loop never reads it.
            let truth = self.world.ground_truth();
            let d = self.last_out.map(|o| o.diagnostics);
            let control_ran = std::mem::take(&mut self.control_ran);
            self.records.push(TickRecord {
                t,
                truth: truth.map(|g| g.pose),
                truth_twist: truth.map(|g| g.twist),
                estimate: est,
                reference: self.path.sample(t),
                command: cmd,
                segment: if t <= self.path.duration() { self.path.segment_at(t) } else { Segment::Straight },
                fix: self.loc.fix(),
                control_step: control_ran,
                status: d.map(|d| d.status).unwrap_or(ControlStatus::Ok),
                solve_us: d.map(|d| d.solve_time_us).unwrap_or(0.0),
                iterations: d.map(|d| d.iterations).unwrap_or(0),
                slip: truth.map(|g| g.slip),
                reinitialised: control_ran && d.is_some_and(|d| d.reinitialised),
            });
            if self.recording_inputs {
                let inputs = self.world.take_inputs();
                if !inputs.is_empty() {
                    self.inputs.push((self.records.len() - 1, inputs));
                }
            }
        }
    }

    /// Ends the trial and computes its metrics.
    pub fn finish(self) -> TrialResult {
        let metrics = metrics::compute(&self.records, MOTOR_DT);
        let stop = self.stopped.filter(|s| *s != SafetyStop::Watchdog);
        TrialResult { controller: self.cfg.controller.kind().name().to_string(), seed: self.cfg.seed, records: self.records, metrics, stop }
    }
}

/// Runs a trial on `path` as fast as possible (generate the path once with
/// [`Path::orchard`] and share it between controllers). `progress` receives
/// the completed fraction.
pub fn run_trial_on(cfg: &TrialConfig, path: &Path, progress: &mut dyn FnMut(f64)) -> Result<TrialResult, ParamError> {
    let never = std::sync::atomic::AtomicBool::new(false);
    Ok(run_trial_cancellable(cfg, path, progress, &never)?.expect("never cancelled"))
}

/// [`run_trial_on`] that checks `cancel` every 1 % of the trial (and at
/// least every simulated second) and returns `None` once it is set.
pub fn run_trial_cancellable(
    cfg: &TrialConfig,
    path: &Path,
    progress: &mut dyn FnMut(f64),
    cancel: &std::sync::atomic::AtomicBool,
) -> Result<Option<TrialResult>, ParamError> {
    let mut r = TrialRunner::new(cfg.clone(), std::sync::Arc::new(path.clone()))?;
    let total = path.duration() + cfg.settle_s;
    let chunk = (total / 100.0).clamp(0.04, 1.0);
    let mut t = 0.0;
    while !r.is_done() {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(None);
        }
        t += chunk;
        r.advance_to(t);
        progress(r.progress());
    }
    progress(1.0);
    Ok(Some(r.finish()))
}

/// Generates the configured path and runs the trial.
pub fn run_trial(cfg: &TrialConfig, progress: &mut dyn FnMut(f64)) -> Result<TrialResult, ParamError> {
    let path = Path::orchard(&cfg.orchard, &cfg.path);
    run_trial_on(cfg, &path, progress)
}
