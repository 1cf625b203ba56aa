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
use crate::link::{LiveStatus, TrialReport, TrialState};
use crate::orchard::Path;
use crate::tracking::TrackingError;
use crate::trial::{SafetyStop, TrialConfig, TrialRunner};
use crate::world::{Clock, World};
use serde::{Deserialize, Serialize};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub enum Command {
    Start { trial_id: i64, cfg: Box<TrialConfig>, path: Arc<Path> },
    Stop(i64),
    Estop,
    Release,
    Shutdown,
}

/// What the spool keeps of a trial's start, to resume it.
#[derive(Serialize, Deserialize)]
struct Start {
    cfg: TrialConfig,
    path: Path,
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

fn idle_live() -> LiveStatus {
    LiveStatus {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
        fix: 0,
        estop: false,
        trial_id: None,
        progress: 0.0,
        error: [0.0; 3],
        command: [0.0; 2],
        reference: [0.0; 2],
        solve_us: 0.0,
        t: 0.0,
        target: [0.0; 3],
        fault: None,
        health: None,
    }
}

/// Starts the onboard thread. Orphaned trials in the spool are resumed
/// (with `resume`) or ended `interrupted` before it takes commands.
pub fn spawn(spool: Arc<Mutex<Spool>>, robot: Robot, time_scale: f64, resume: bool, on_data: Arc<dyn Fn() + Send + Sync>) -> Onboard {
    let (tx, rx) = std::sync::mpsc::channel();
    let live = Arc::new(Mutex::new(idle_live()));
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
            Loop { rx, live: l, spool: s, current: c, robot, scale: time_scale.max(0.01), on_data, estop: false, cur, last_commit: Instant::now(), watchdog }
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
    let world = robot.world(&st.cfg, &st.path);
    let mut runner = TrialRunner::with_world(st.cfg, Arc::new(st.path), world).ok()?;
    let n = usize::try_from(samples).ok()?;
    while runner.records().len() < n && !runner.is_done() {
        let t = runner.time() + 0.2;
        runner.advance_to(t);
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
    last_commit: Instant,
    /// systemd's notifications, under a unit with `Type=notify`.
    watchdog: Option<crate::agent::watchdog::Notifier>,
}

impl Loop {
    /// How long the thread may wait for a command before the loop is due.
    fn wait(&self) -> Duration {
        let poll = Duration::from_millis(20);
        match &self.cur {
            Some(c) if c.runner.clock() == Clock::Wall => {
                Duration::from_secs_f64((c.runner.next_event_time() - c.runner.world_time()).clamp(0.0, poll.as_secs_f64()))
            }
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
                        None => self.robot.halt(),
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
            let world = self.robot.world(&cfg, &path);
            match TrialRunner::with_world(cfg.clone(), path.clone(), world) {
                Ok(runner) => {
                    let start = serde_json::to_string(&Start { cfg, path: (*path).clone() }).unwrap_or_default();
                    match self.spool.lock().expect("spool lock").begin(trial_id, start) {
                        Ok(()) => {
                            self.cur = Some(Current { id: trial_id, runner, sent: 0, published: 0, last_wall: Instant::now(), stop_reason: None });
                            *self.current.lock().expect("current lock") = Some(trial_id);
                        }
                        Err(e) => {
                            self.fault(Some(format!("spool write failed: {e}")));
                            refuse(&self.spool, &format!("the telemetry spool cannot be written: {e}"));
                        }
                    }
                }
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
        for r in &c.runner.records()[c.sent..] {
            // A failed push still keeps the record (in memory).
            if let Err(e) = sp.push(c.id, *r) {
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

    fn tick(&mut self) {
        let Some(c) = self.cur.as_mut() else {
            self.live.lock().expect("live lock").estop = self.estop;
            if self.last_commit.elapsed() >= COMMIT_INTERVAL {
                let _ = self.spool.lock().expect("spool lock").commit();
                self.last_commit = Instant::now();
            }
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
            self.end(c, state, reason, stop);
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
        for r in &cur.runner.records()[cur.sent..] {
            let _ = sp.push(id, *r);
            cur.sent += 1;
        }
        let total = sp.total(id);
        if let Err(e) = sp.end(TrialReport { trial_id: id, state, total_samples: Some(total), reason, safety }) {
            drop(sp);
            self.fault(Some(format!("spool write failed: {e}")));
        }
    }
}
