//! The trial runner: the agent's loops against the mock motors on a
//! simulated clock.
//!
//! Physics at 1 kHz; motors commanded at 25 Hz; EKF at 14 Hz (wheel
//! odometry, IMU, and GNSS whenever a new GGA sentence arrived); GNSS at
//! 5 Hz; the controller at 5 Hz on the latest estimate. Every 25 Hz motor
//! tick records ground truth, estimate, reference, command and the last
//! control step's diagnostics. Deterministic for a seed, and far faster than
//! real time: nothing here reads a clock except the controllers' solve-time
//! diagnostics, which never feed back.

use crate::control::{build, ControlStatus, Controller, ControllerParams, ParamError};
use crate::estimation::{Ekf, EkfParams};
use crate::geometry::{Pose, Twist};
use crate::metrics::{self, TrialMetrics};
use crate::motors::{Motors, SimMotors};
use crate::orchard::{Orchard, Path, PathSpec, Segment};
use crate::reference::{ReferenceSample, Trajectory};
use crate::sensors::encoder::WheelOdometry;
use crate::sensors::gnss::{parse_gga, GnssReceiver, LocalFrame};
use crate::sensors::imu::ImuModel;
use crate::sim::{PlantKind, PlatformParams, Terrain, TerrainKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One 25 Hz record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    pub t: f64,
    pub truth: Pose,
    pub truth_twist: Twist,
    pub estimate: Pose,
    pub reference: ReferenceSample,
    pub command: Twist,
    pub segment: Segment,
    /// GGA fix quality of the latest sentence.
    pub fix: u8,
    /// True on the ticks where the controller ran.
    pub control_step: bool,
    pub status: ControlStatus,
    pub solve_us: f64,
    pub iterations: u32,
    /// Mean absolute wheel slip.
    pub slip: f64,
}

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
}

/// Control period T [s] and record period [s].
pub const CONTROL_DT: f64 = 0.2;
pub const MOTOR_DT: f64 = 0.04;
pub const EKF_RATE_HZ: f64 = 14.0;

/// Runs a trial on `path` (generate it once with [`Path::orchard`] and share
/// it between controllers). `progress` receives the completed fraction.
pub fn run_trial_on(
    cfg: &TrialConfig,
    path: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<TrialResult, ParamError> {
    let mut controller: Box<dyn Controller> = build(&cfg.controller)?;
    let horizon = match &cfg.controller {
        ControllerParams::Nmpc(p) => p.horizon,
        ControllerParams::Tbnmpc(p) => p.horizon,
        ControllerParams::Mpsmc(p) => p.horizon,
        _ => 10,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (x0, x1, y0, y1) = cfg.orchard.extent();
    let terrain = Terrain::orchard(
        cfg.terrain,
        cfg.seed,
        (x0 - 5.0, x1 + 5.0, y0 - 5.0, y1 + 5.0),
    );
    let start = path.samples[0].pose();
    let mut motors = SimMotors::new(cfg.plant, cfg.platform.clone(), start, terrain);
    let (cpr, radius) = motors.encoder_geometry();
    let mut odom = WheelOdometry::new(cpr, radius, cfg.odometry_chi * cfg.platform.track);
    let mut imu = ImuModel::new(&mut rng);
    let frame = LocalFrame::simcoe();
    let mut gnss = GnssReceiver::new(frame);
    let mut ekf = Ekf::new(cfg.ekf.clone(), start);
    let duration = path.duration() + cfg.settle_s;
    let steps = (duration * 1000.0).round() as u64;
    let mut records = Vec::with_capacity((duration / MOTOR_DT) as usize + 2);
    let mut command = Twist::ZERO;
    let mut last_out = None;
    let mut pending_gga: Option<String> = None;
    let mut fix = 4u8;
    let mut next_ekf = 0.0f64;
    let mut last_ekf = 0.0f64;
    let ekf_dt = 1.0 / EKF_RATE_HZ;
    let mut control_ran = false;
    let report_every = (steps / 100).max(1);
    for k in 0..steps {
        let t = k as f64 * 1e-3;
        // GNSS, 5 Hz, offset half a period from the controller.
        if k % 200 == 100 {
            let s = motors.truth().pose;
            pending_gga = Some(gnss.epoch(t, s.x, s.y, &mut rng));
        }
        // EKF, 14 Hz.
        if t + 1e-9 >= next_ekf {
            let dt = t - last_ekf;
            if dt > 0.0 {
                ekf.predict(dt);
            }
            last_ekf = t;
            next_ekf += ekf_dt;
            if let Some(o) = odom.update(t, motors.encoders()) {
                ekf.update_wheels(o);
            }
            let truth = *motors.truth();
            let sample = imu.sample(truth.pose.theta, truth.omega, ekf_dt, &mut rng);
            ekf.update_gyro(sample.yaw_rate);
            ekf.update_yaw(sample.yaw);
            if let Some(s) = pending_gga.take() {
                match parse_gga(&s, &frame) {
                    Ok(f) => {
                        fix = f.quality;
                        ekf.update_gnss(f.x, f.y, f.quality);
                    }
                    Err(_) => fix = 0,
                }
            }
        }
        // Controller, 5 Hz.
        if k % 200 == 0 {
            let window = path.window(t, horizon, CONTROL_DT);
            let out = controller.step(t, &ekf.pose(), &window);
            command = out.command;
            last_out = Some(out);
            control_ran = true;
        }
        // Motors, 25 Hz: command and record.
        if k % 40 == 0 {
            motors.command(command);
            let truth = *motors.truth();
            let d = last_out.map(|o| o.diagnostics);
            records.push(TickRecord {
                t,
                truth: truth.pose,
                truth_twist: truth.twist(),
                estimate: ekf.pose(),
                reference: path.sample(t),
                command,
                segment: if t <= path.duration() {
                    path.segment_at(t)
                } else {
                    Segment::Straight
                },
                fix,
                control_step: std::mem::take(&mut control_ran),
                status: d.map(|d| d.status).unwrap_or(ControlStatus::Ok),
                solve_us: d.map(|d| d.solve_time_us).unwrap_or(0.0),
                iterations: d.map(|d| d.iterations).unwrap_or(0),
                slip: truth.slip,
            });
        }
        motors.advance(1e-3);
        if k % report_every == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    progress(1.0);
    let metrics = metrics::compute(&records, MOTOR_DT);
    Ok(TrialResult {
        controller: cfg.controller.kind().name().to_string(),
        seed: cfg.seed,
        records,
        metrics,
    })
}

/// Generates the configured path and runs the trial.
pub fn run_trial(
    cfg: &TrialConfig,
    progress: &mut dyn FnMut(f64),
) -> Result<TrialResult, ParamError> {
    let path = Path::orchard(&cfg.orchard, &cfg.path);
    run_trial_on(cfg, &path, progress)
}
