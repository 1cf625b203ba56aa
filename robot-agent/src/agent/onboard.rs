//! The onboard loop: one thread that owns the motors and runs the trial,
//! whatever the link does. Simulated time advances at `time_scale` × wall
//! time; every record goes to the spool. The e-stop latches here: it stops
//! the motors within one motor period, ends the running trial, and refuses
//! new ones until released.

use crate::agent::spool::Spool;
use crate::link::{LiveStatus, TrialReport, TrialState};
use crate::orchard::Path;
use crate::tracking::TrackingError;
use crate::trial::{SafetyStop, TrialConfig, TrialRunner};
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

/// Handle to the onboard thread.
pub struct Onboard {
    pub tx: Sender<Command>,
    pub live: Arc<Mutex<LiveStatus>>,
    pub spool: Arc<Mutex<Spool>>,
    pub thread: Option<std::thread::JoinHandle<()>>,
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
    }
}

pub fn spawn(spool: Arc<Mutex<Spool>>, time_scale: f64, on_data: Arc<dyn Fn() + Send + Sync>) -> Onboard {
    let (tx, rx) = std::sync::mpsc::channel();
    let live = Arc::new(Mutex::new(idle_live()));
    let (l, s) = (live.clone(), spool.clone());
    let thread = std::thread::Builder::new().name("aros-onboard".into()).spawn(move || run(rx, l, s, time_scale.max(0.01), on_data)).ok();
    Onboard { tx, live, spool, thread }
}

struct Current {
    id: i64,
    runner: TrialRunner,
    sent: usize,
    last_wall: Instant,
    stop_reason: Option<(TrialState, String)>,
}

fn end(cur: Current, spool: &Mutex<Spool>, state: TrialState, reason: Option<String>) {
    let id = cur.id;
    let mut sp = spool.lock().expect("spool lock");
    for r in &cur.runner.records()[cur.sent..] {
        let _ = sp.push(id, *r);
    }
    let total = sp.total(id);
    let _ = sp.end(TrialReport { trial_id: id, state, total_samples: Some(total), reason });
}

fn run(rx: Receiver<Command>, live: Arc<Mutex<LiveStatus>>, spool: Arc<Mutex<Spool>>, scale: f64, on_data: Arc<dyn Fn() + Send + Sync>) {
    let mut estop = false;
    let mut cur: Option<Current> = None;
    loop {
        let cmd = match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(c) => Some(c),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        match cmd {
            Some(Command::Shutdown) => return,
            Some(Command::Estop) => {
                estop = true;
                if let Some(c) = cur.as_mut() {
                    c.runner.estop();
                    c.stop_reason.get_or_insert((TrialState::Stopped, "e-stop".into()));
                }
            }
            Some(Command::Release) => estop = false,
            Some(Command::Stop(id)) => {
                if let Some(c) = cur.as_mut().filter(|c| c.id == id) {
                    c.runner.estop();
                    c.stop_reason.get_or_insert((TrialState::Stopped, "stopped by the operator".into()));
                }
            }
            Some(Command::Start { trial_id, cfg, path }) => {
                let refuse = |why: &str| {
                    let _ = spool.lock().expect("spool lock").end(TrialReport {
                        trial_id,
                        state: TrialState::Failed,
                        total_samples: Some(0),
                        reason: Some(why.into()),
                    });
                };
                if estop {
                    refuse("the robot is e-stopped");
                } else if cur.is_some() {
                    refuse("the robot is busy with another trial");
                } else if !spool.lock().expect("spool lock").has_room() {
                    refuse("the telemetry spool is full; reconnect to the server to drain it");
                } else {
                    match TrialRunner::new(*cfg, path) {
                        Ok(runner) => cur = Some(Current { id: trial_id, runner, sent: 0, last_wall: Instant::now(), stop_reason: None }),
                        Err(e) => refuse(&e.to_string()),
                    }
                }
                on_data();
            }
            None => {}
        }
        if let Some(c) = cur.as_mut() {
            let now = Instant::now();
            let dt = now.duration_since(c.last_wall).as_secs_f64().min(0.25);
            c.last_wall = now;
            let t = c.runner.time() + dt * scale;
            c.runner.advance_to(t);
            {
                let mut sp = spool.lock().expect("spool lock");
                for r in &c.runner.records()[c.sent..] {
                    let _ = sp.push(c.id, *r);
                }
            }
            c.sent = c.runner.records().len();
            let (est, fix, _) = c.runner.live();
            if let Some(r) = c.runner.records().last() {
                let e = TrackingError::between(&est, &r.reference.pose());
                *live.lock().expect("live lock") = LiveStatus {
                    x: est.x,
                    y: est.y,
                    theta: est.theta,
                    fix,
                    estop,
                    trial_id: Some(c.id),
                    progress: c.runner.progress(),
                    error: [e.x, e.y, e.theta],
                    command: [r.command.v, r.command.omega],
                    reference: [r.reference.v, r.reference.omega],
                    solve_us: r.solve_us,
                    t: r.t,
                    target: [r.reference.x, r.reference.y, r.reference.theta],
                };
            }
            on_data();
            let safety = c.runner.safety_stop().filter(|s| *s != SafetyStop::Watchdog && *s != SafetyStop::Estop);
            if c.stop_reason.is_some() || safety.is_some() || c.runner.is_done() {
                let stopped_now = c.runner.is_done() || c.stop_reason.is_some();
                if stopped_now || safety.is_some() {
                    let c = cur.take().expect("current trial");
                    let (state, reason) = match (&c.stop_reason, safety) {
                        (Some((s, r)), _) => (*s, Some(r.clone())),
                        (None, Some(s)) => (TrialState::Failed, Some(format!("safety stop: {s:?}"))),
                        (None, None) => (TrialState::Completed, None),
                    };
                    end(c, &spool, state, reason);
                    live.lock().expect("live lock").trial_id = None;
                    on_data();
                }
            }
        } else {
            live.lock().expect("live lock").estop = estop;
        }
    }
}
