//! The onboard loop: one thread that owns the robot and runs the trial,
//! whatever the link does. A simulated world's time advances at
//! `time_scale` × wall time, checked every 20 ms; a real robot's is the
//! wall clock, and the thread sleeps exactly until the loop's next event
//! (a motor tick, an EKF tick or a control step), so commands go out on
//! time. Every record goes to the spool, committed (fsynced) at least every
//! [`COMMIT_INTERVAL`]; a real robot's EKF estimate is published at each
//! EKF tick. The e-stop latches here: it commands zero at once (and again
//! every motor period), ends the running trial, and refuses new ones until
//! released; with no trial running it still stops a real base.
//!
//! **Between trials** the robot is on standby ([`crate::standby`]): its
//! EKF runs on its sensors, so its pose, fix and sensors are in every live
//! status and a real robot's estimate is published, trial or not. A trial
//! starts from the standby's estimate, and the standby after it from the
//! trial's; a simulated robot stays where its last trial left it.
//!
//! **Teleoperation** drives the standby ([`crate::teleop`]): a driver's
//! twists are taken only with no trial running and no e-stop latched (the
//! e-stop zeroes the motors at once), and a trial's start ends the drive.
//! While driven, a simulated robot's world runs at wall time whatever the
//! time scale, so the deadman and the caps hold in real seconds.
//!
//! **Restarts.** A trial the spool holds without an end was running when
//! the agent stopped. With `resume` on a simulated robot (its world is
//! deterministic for its seed), the trial is replayed to its last spooled
//! sample and continues from there, so the server receives one unbroken
//! trial. Otherwise it ends `interrupted`, and its spooled samples are
//! still delivered. On shutdown a real robot's trial ends `interrupted` at
//! once, and the base gets zero twists for half a second.
//!
//! **Spool faults.** When a record cannot be written, the trial stops
//! safely (motors zero, as for the e-stop) and ends `failed`, and the fault
//! is shown in the live status until a later write succeeds.

use crate::agent::robot::Robot;
use crate::agent::spool::{Spool, COMMIT_INTERVAL};
use crate::geometry::{Pose, Twist};
use crate::link::{LiveStatus, TrialReport, TrialState};
use crate::localizer::Localizer;
use crate::orchard::{Orchard, Path};
use crate::standby::Standby;
use crate::tracking::TrackingError;
use crate::trial::{SafetyStop, TrialConfig, TrialRunner};
use crate::world::{Clock, World};
use serde::{Deserialize, Serialize};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub enum Command {
    Start {
        trial_id: i64,
        cfg: Box<TrialConfig>,
        path: Arc<Path>,
    },
    Stop(i64),
    Estop,
    Release,
    /// A driver's twist, and the settings' caps on it (|v|, |ω|).
    Teleop {
        cmd: Twist,
        max: Twist,
    },
    TeleopEnd,
    Shutdown,
}

/// What the spool keeps of a trial's start, to resume it.
#[derive(Serialize, Deserialize)]
struct Start {
    cfg: TrialConfig,
    path: Path,
    /// Where the simulated robot stood and the EKF's estimate when the
    /// trial began (absent: the path's first pose, both).
    #[serde(default)]
    at: Option<Pose>,
    #[serde(default)]
    estimate: Option<Pose>,
}

impl Start {
    /// The trial's world and its runner, the robot and its estimate where
    /// the start says.
    fn runner(self, robot: &Robot) -> Result<TrialRunner<Box<dyn World>>, crate::control::ParamError> {
        let first = self.path.samples[0].pose();
        let world = robot.world_at(&self.cfg, self.at.unwrap_or(first));
        let loc = Localizer::new(self.cfg.ekf.clone(), self.cfg.orchard.frame(), self.estimate.unwrap_or(first));
        let mut runner = TrialRunner::with_localizer(self.cfg, Arc::new(self.path), world, loc)?;
        runner.record_inputs();
        Ok(runner)
    }
}

/// A runner's raw inputs by the index of their record (the inputs of
/// records sent already, on a resumed trial, are dropped with the map).
fn inputs_by_record(inputs: Vec<(usize, Vec<crate::raw_input::RawInput>)>) -> std::collections::HashMap<usize, Vec<crate::raw_input::RawInput>> {
    inputs.into_iter().collect()
}

/// Handle to the onboard thread.
pub struct Onboard {
    pub tx: Sender<Command>,
    pub live: Arc<Mutex<LiveStatus>>,
    pub spool: Arc<Mutex<Spool>>,
    /// The trial being driven now, if any.
    pub current: Arc<Mutex<Option<i64>>>,
    pub thread: Option<std::thread::JoinHandle<()>>,
}

impl Onboard {
    /// The trials this agent holds: spooled, or running now.
    pub fn held(&self) -> Vec<i64> {
        let mut ids = self.spool.lock().expect("spool lock").held();
        if let Some(id) = *self.current.lock().expect("current lock") {
            if !ids.contains(&id) {
                ids.push(id);
            }
        }
        ids
    }
}

impl Drop for Onboard {
    fn drop(&mut self) {
        let _ = self.tx.send(Command::Shutdown);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the onboard thread. Orphaned trials in the spool are resumed
/// (with `resume`) or ended `interrupted` before it takes commands.
pub fn spawn(spool: Arc<Mutex<Spool>>, robot: Robot, time_scale: f64, resume: bool, on_data: Arc<dyn Fn() + Send + Sync>) -> Onboard {
    let (tx, rx) = std::sync::mpsc::channel();
    let live = Arc::new(Mutex::new(LiveStatus::idle()));
    let current = Arc::new(Mutex::new(None));
    let (l, s, c) = (live.clone(), spool.clone(), current.clone());
    let thread = std::thread::Builder::new()
        .name("aros-onboard".into())
        .spawn(move || {
            let cur = recover(&s, &robot, resume && robot.resumable());
            *c.lock().expect("current lock") = cur.as_ref().map(|c| c.id);
            let watchdog = crate::agent::watchdog::Notifier::from_env();
            if let Some(w) = &watchdog {
                w.ready();
            }
            let orchard = Orchard::simcoe();
            let standby = cur.is_none().then(|| robot.standby(&orchard, None));
            Loop {
                rx,
                live: l,
                spool: s,
                current: c,
                robot,
                scale: time_scale.max(0.01),
                on_data,
                estop: false,
                cur,
                standby,
                orchard,
                last_wall: Instant::now(),
                published: 0,
                last_commit: Instant::now(),
                watchdog,
            }
            .run()
        })
        .ok();
    Onboard { tx, live, spool, current, thread }
}

struct Current {
    id: i64,
    runner: TrialRunner<Box<dyn World>>,
    sent: usize,
    /// EKF ticks already published.
    published: u64,
    last_wall: Instant,
    stop_reason: Option<(TrialState, String)>,
}

/// Resumes the first orphan that can be resumed; ends every other one.
fn recover(spool: &Mutex<Spool>, robot: &Robot, resume: bool) -> Option<Current> {
    let orphans = spool.lock().expect("spool lock").orphans();
    let mut resumed = None;
    for o in orphans {
        let start = o.start.as_deref().and_then(|s| serde_json::from_str::<Start>(s).ok());
        let replayed = match (resume && resumed.is_none(), start) {
            (true, Some(st)) => replay(o.trial_id, robot, st, o.samples),
            _ => None,
        };
        match replayed {
            Some(c) => resumed = Some(c),
            None => {
                let reason = "the agent restarted mid-trial and could not resume it; every spooled sample is delivered".to_string();
                let _ = spool.lock().expect("spool lock").end(TrialReport {
                    trial_id: o.trial_id,
                    state: TrialState::Interrupted,
                    total_samples: Some(o.samples),
                    reason: Some(reason),
                    safety: None,
                });
            }
        }
    }
    resumed
}

/// Rebuilds a trial's runner and replays it past `samples` records. The
/// world is deterministic for its seed, so the replayed records equal the
/// spooled ones; those past the spool are the trial's continuation and are
/// pushed from seq `samples` on.
fn replay(id: i64, robot: &Robot, st: Start, samples: u64) -> Option<Current> {
    let mut runner = st.runner(robot).ok()?;
    let n = usize::try_from(samples).ok()?;
    while runner.records().len() < n && !runner.is_done() {
        // Record i is the tick at i·MOTOR_DT: stop at the spool's last,
        // so every input taken here is a spooled record's, spooled with it.
        let t = (runner.time() + 0.2).min(n as f64 * crate::trial::MOTOR_DT);
        runner.advance_to(t);
        drop(runner.take_inputs());
    }
    (runner.records().len() >= n).then(|| Current { id, runner, sent: n, published: 0, last_wall: Instant::now(), stop_reason: None })
}

struct Loop {
    rx: Receiver<Command>,
    live: Arc<Mutex<LiveStatus>>,
    spool: Arc<Mutex<Spool>>,
    current: Arc<Mutex<Option<i64>>>,
    robot: Robot,
    scale: f64,
    on_data: Arc<dyn Fn() + Send + Sync>,
    estop: bool,
    cur: Option<Current>,
    /// The robot between trials (None while one runs).
    standby: Option<Standby<Box<dyn World>>>,
    /// The orchard of the last trial: the standby's map frame.
    orchard: Orchard,
    /// When the standby last advanced, and the EKF ticks it published.
    last_wall: Instant,
    published: u64,
    last_commit: Instant,
    /// systemd's notifications, under a unit with `Type=notify`.
    watchdog: Option<crate::agent::watchdog::Notifier>,
}

impl Loop {
    /// How long the thread may wait for a command before the loop is due.
    fn wait(&self) -> Duration {
        let poll = Duration::from_millis(20);
        let until = |next: f64, now: f64| Duration::from_secs_f64((next - now).clamp(0.0, poll.as_secs_f64()));
        match (&self.cur, &self.standby) {
            (Some(c), _) if c.runner.clock() == Clock::Wall => until(c.runner.next_event_time(), c.runner.world_time()),
            (None, Some(s)) if s.clock() == Clock::Wall => until(s.next_event_time(), s.world_time()),
            _ => poll,
        }
    }

    fn run(mut self) {
        loop {
            // systemd's watchdog hears from the loop itself: a hung loop is restarted.
            if let Some(w) = self.watchdog.as_mut() {
                w.ping();
            }
            let cmd = match self.rx.recv_timeout(self.wait()) {
                Ok(c) => Some(c),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            match cmd {
                Some(Command::Shutdown) => {
                    if !self.robot.resumable() {
                        if let Some(c) = self.cur.take() {
                            self.end(c, TrialState::Interrupted, Some("the agent was shut down (SIGINT or SIGTERM); the robot was stopped".into()), None);
                        }
                    }
                    let _ = self.spool.lock().expect("spool lock").commit();
                    self.robot.shutdown();
                    return;
                }
                Some(Command::Estop) => {
                    self.estop = true;
                    match self.cur.as_mut() {
                        Some(c) => {
                            c.runner.estop();
                            c.stop_reason.get_or_insert((TrialState::Stopped, "e-stop".into()));
                        }
                        None => {
                            if let Some(s) = self.standby.as_mut() {
                                s.estop();
                            }
                            self.robot.halt();
                        }
                    }
                }
                Some(Command::Teleop { cmd, max }) => {
                    if let Some(s) = self.standby.as_mut().filter(|_| !self.estop && self.cur.is_none()) {
                        if !s.driving() {
                            // The drive starts at the wall clock's now.
                            self.last_wall = Instant::now();
                        }
                        s.drive(cmd, max);
                    }
                }
                Some(Command::TeleopEnd) => {
                    if let Some(s) = self.standby.as_mut() {
                        s.end_drive();
                    }
                }
                Some(Command::Release) => self.estop = false,
                Some(Command::Stop(id)) => {
                    if let Some(c) = self.cur.as_mut().filter(|c| c.id == id) {
                        c.runner.estop();
                        c.stop_reason.get_or_insert((TrialState::Stopped, "stopped by the operator".into()));
                    }
                }
                Some(Command::Start { trial_id, cfg, path }) => self.start(trial_id, *cfg, path),
                None => {}
            }
            self.tick();
        }
    }

    fn start(&mut self, trial_id: i64, cfg: TrialConfig, path: Arc<Path>) {
        let refuse = |spool: &Mutex<Spool>, why: &str| {
            let _ = spool.lock().expect("spool lock").end(TrialReport {
                trial_id,
                state: TrialState::Failed,
                total_samples: Some(0),
                reason: Some(why.into()),
                safety: None,
            });
        };
        if self.estop {
            refuse(&self.spool, "the robot is e-stopped");
        } else if self.cur.as_ref().is_some_and(|c| c.id == trial_id) || self.spool.lock().expect("spool lock").held().contains(&trial_id) {
            // A repeated start of a trial this agent already holds changes nothing.
        } else if self.cur.is_some() {
            refuse(&self.spool, "the robot is busy with another trial");
        } else if !self.spool.lock().expect("spool lock").has_room() {
            refuse(&self.spool, "the telemetry spool is full; reconnect to the server to drain it");
        } else {
            // The trial begins where the robot stands, from its estimate.
            let (at, estimate) = match &self.standby {
                Some(s) => (s.ground_truth().map(|g| g.pose), Some(s.live().0)),
                None => (None, None),
            };
            let start = Start { cfg: cfg.clone(), path: (*path).clone(), at, estimate };
            let record = serde_json::to_string(&start).unwrap_or_default();
            match start.runner(&self.robot) {
                Ok(runner) => match self.spool.lock().expect("spool lock").begin(trial_id, record) {
                    Ok(()) => {
                        self.orchard = cfg.orchard.clone();
                        self.standby = None;
                        self.cur = Some(Current { id: trial_id, runner, sent: 0, published: 0, last_wall: Instant::now(), stop_reason: None });
                        *self.current.lock().expect("current lock") = Some(trial_id);
                    }
                    Err(e) => {
                        self.fault(Some(format!("spool write failed: {e}")));
                        refuse(&self.spool, &format!("the telemetry spool cannot be written: {e}"));
                    }
                },
                Err(e) => refuse(&self.spool, &e.to_string()),
            }
        }
        (self.on_data)();
    }

    fn fault(&self, fault: Option<String>) {
        self.live.lock().expect("live lock").fault = fault;
    }

    /// Pushes the runner's new records; on a write error stops the trial safely.
    fn spool_records(&mut self) {
        let Some(c) = self.cur.as_mut() else { return };
        let mut sp = self.spool.lock().expect("spool lock");
        let mut err = None;
        let mut inputs = inputs_by_record(c.runner.take_inputs());
        for (i, r) in c.runner.records().iter().enumerate().skip(c.sent) {
            // A failed push still keeps the record (in memory).
            if let Err(e) = sp.push_with(c.id, *r, inputs.remove(&i).unwrap_or_default()) {
                err.get_or_insert(e);
            }
            c.sent += 1;
        }
        if err.is_none() && self.last_commit.elapsed() >= COMMIT_INTERVAL / 2 {
            err = sp.commit().err();
            self.last_commit = Instant::now();
        }
        drop(sp);
        match err {
            Some(e) => {
                c.runner.estop();
                c.stop_reason.get_or_insert((TrialState::Failed, format!("safety stop: the telemetry spool cannot be written ({e})")));
                self.fault(Some(format!("spool write failed: {e}")));
            }
            None => {
                if self.live.lock().expect("live lock").fault.as_deref().is_some_and(|f| f.starts_with("spool write failed")) {
                    self.fault(None);
                }
            }
        }
    }

    /// Between trials: the standby's localizer advances, and the live
    /// status shows where the robot is.
    fn stand_by(&mut self) {
        let s = self.standby.get_or_insert_with(|| self.robot.standby(&self.orchard, None));
        let now = Instant::now();
        let dt = now.duration_since(self.last_wall).as_secs_f64().min(0.25);
        self.last_wall = now;
        let scale = if s.driving() { 1.0 } else { self.scale };
        let t = match s.clock() {
            Clock::Wall => s.world_time(),
            Clock::Simulated => s.time() + dt * scale,
        };
        s.advance_to(t);
        let e = s.estimate();
        if e.ticks > self.published {
            self.published = e.ticks;
            self.robot.publish_estimate(&e);
        }
        let (pose, fix) = s.live();
        let sensing = s.sensing();
        let mut live = self.live.lock().expect("live lock");
        live.x = pose.x;
        live.y = pose.y;
        live.theta = pose.theta;
        live.fix = fix;
        live.sensing = Some(Box::new(sensing));
        live.estop = self.estop;
        let drive = s.drive_status();
        live.command = drive.map(|(c, _)| c.to_array()).unwrap_or([0.0; 2]);
        live.drive = drive.map(|(_, d)| d);
        if self.last_commit.elapsed() >= COMMIT_INTERVAL {
            let _ = self.spool.lock().expect("spool lock").commit();
            self.last_commit = Instant::now();
        }
    }

    fn tick(&mut self) {
        let Some(c) = self.cur.as_mut() else {
            self.stand_by();
            return;
        };
        let now = Instant::now();
        let dt = now.duration_since(c.last_wall).as_secs_f64().min(0.25);
        c.last_wall = now;
        let t = match c.runner.clock() {
            Clock::Wall => c.runner.world_time(),
            Clock::Simulated => c.runner.time() + dt * self.scale,
        };
        c.runner.advance_to(t);
        let e = c.runner.estimate();
        if e.ticks > c.published {
            c.published = e.ticks;
            self.robot.publish_estimate(&e);
        }
        self.spool_records();
        let Some(c) = self.cur.as_mut() else { return };
        let (est, fix) = c.runner.live();
        if let Some(r) = c.runner.records().last() {
            let e = TrackingError::between(&est, &r.reference.pose());
            let mut live = self.live.lock().expect("live lock");
            let fault = live.fault.take();
            *live = LiveStatus {
                x: est.x,
                y: est.y,
                theta: est.theta,
                fix,
                estop: self.estop,
                trial_id: Some(c.id),
                progress: c.runner.progress(),
                error: [e.x, e.y, e.theta],
                command: [r.command.v, r.command.omega],
                reference: [r.reference.v, r.reference.omega],
                solve_us: r.solve_us,
                t: r.t,
                target: [r.reference.x, r.reference.y, r.reference.theta],
                fault,
                health: None,
                sensing: Some(Box::new(c.runner.sensing())),
                drive: None,
            };
        }
        (self.on_data)();
        let safety = c.runner.safety_stop().filter(|s| *s != SafetyStop::Watchdog && *s != SafetyStop::Estop);
        if c.stop_reason.is_some() || safety.is_some() || c.runner.is_done() {
            let c = self.cur.take().expect("current trial");
            let (state, reason) = match (&c.stop_reason, safety) {
                (Some((s, r)), _) => (*s, Some(r.clone())),
                (None, Some(s)) => (TrialState::Failed, Some(format!("safety stop: {}", self.robot.describe(s)))),
                (None, None) => (TrialState::Completed, None),
            };
            // The report names the safety stop of any early end (an e-stop's too).
            let stop = c.runner.safety_stop().filter(|_| state != TrialState::Completed);
            // The robot stands by where the trial left it, its estimate carried on.
            let at = c.runner.ground_truth().map(|g| g.pose);
            let loc = c.runner.localizer().carried(c.runner.time());
            self.end(c, state, reason, stop);
            self.standby = Some(self.robot.standby(&self.orchard, Some((at, loc))));
            self.last_wall = Instant::now();
            self.published = 0;
            self.live.lock().expect("live lock").trial_id = None;
            *self.current.lock().expect("current lock") = None;
            (self.on_data)();
        }
    }

    fn end(&mut self, mut cur: Current, state: TrialState, reason: Option<String>, safety: Option<SafetyStop>) {
        let id = cur.id;
        match (state, &reason) {
            (TrialState::Completed, _) => tracing::info!(trial_id = id, ?state, "trial ended"),
            (_, Some(r)) if r.starts_with("safety stop") => tracing::warn!(trial_id = id, ?state, reason = %r, "safety stop"),
            _ => tracing::info!(trial_id = id, ?state, reason = reason.as_deref().unwrap_or(""), "trial ended"),
        }
        let mut sp = self.spool.lock().expect("spool lock");
        let mut inputs = inputs_by_record(cur.runner.take_inputs());
        for (i, r) in cur.runner.records().iter().enumerate().skip(cur.sent) {
            let _ = sp.push_with(id, *r, inputs.remove(&i).unwrap_or_default());
            cur.sent += 1;
        }
        let total = sp.total(id);
        if let Err(e) = sp.end(TrialReport { trial_id: id, state, total_samples: Some(total), reason, safety }) {
            drop(sp);
            self.fault(Some(format!("spool write failed: {e}")));
        }
    }
}
