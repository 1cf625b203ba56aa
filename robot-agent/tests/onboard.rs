//! The onboard loop's promises about the spool: a record that cannot be
//! written stops the trial safely (it ends `failed`, naming the spool, and
//! the fault shows in the live status), and a trial interrupted by an agent
//! restart is resumed to the sample or ended `interrupted`.

use aros_agent::agent::onboard::{self, Command};
use aros_agent::agent::robot::Robot;
use aros_agent::agent::spool::Spool;
use aros_agent::control::{ControllerKind, ControllerParams};
use aros_agent::link::TrialState;
use aros_agent::orchard::{Orchard, Path, PathSpec};
use aros_agent::trial::TrialConfig;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn dir(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("aros-onboard-{tag}-")).tempdir().unwrap()
}

fn start(trial_id: i64) -> Command {
    let path = Path::orchard(&Orchard::simcoe(), &PathSpec { target_duration: 60.0, ..Default::default() });
    let cfg = TrialConfig { controller: ControllerParams::default_for(ControllerKind::Pd), ..Default::default() };
    Command::Start { trial_id, cfg: Box::new(cfg), path: Arc::new(path) }
}

fn wait_report(spool: &Mutex<Spool>, secs: u64) -> Option<aros_agent::link::TrialReport> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        // The lock is held only to drain, as the agent's link does, never
        // over the sleep: the onboard loop needs it for every record.
        {
            let mut sp = spool.lock().unwrap();
            while !sp.next_batches(10_000).is_empty() {}
            if let Some(r) = sp.reports_to_send().pop() {
                return Some(r);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

#[test]
#[cfg(target_os = "linux")]
fn a_spool_that_cannot_be_written_stops_the_trial_safely() {
    let d = dir("full");
    let spool = Arc::new(Mutex::new(Spool::open(Some(d.path().into()), 1_000_000).unwrap()));
    // Every write to this trial's samples fails with ENOSPC.
    std::os::unix::fs::symlink("/dev/full", d.path().join("trial-5.jsonl")).unwrap();
    let ob = onboard::spawn(spool.clone(), Robot::sim(), 20.0, false, Arc::new(|| {}));
    ob.tx.send(start(5)).unwrap();
    let r = wait_report(&spool, 10).expect("the trial ends");
    assert_eq!(r.state, TrialState::Failed, "{r:?}");
    assert!(r.reason.as_deref().unwrap_or("").contains("spool"), "{r:?}");
    assert!(ob.live.lock().unwrap().fault.as_deref().unwrap_or("").contains("spool write failed"));
    drop(ob);
}

#[test]
fn an_agent_restart_resumes_the_trial_or_ends_it_interrupted() {
    for resume in [true, false] {
        let d = dir(if resume { "resume" } else { "interrupt" });
        let spool = Arc::new(Mutex::new(Spool::open(Some(d.path().into()), 1_000_000).unwrap()));
        let ob = onboard::spawn(spool.clone(), Robot::sim(), 5.0, false, Arc::new(|| {}));
        ob.tx.send(start(9)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while spool.lock().unwrap().total(9) < 60 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        // A crash: the thread stops without ending the trial (Shutdown commits, as the OS would keep the writes).
        drop(ob);
        let spooled = Spool::open(Some(d.path().into()), 1_000_000).unwrap().total(9);
        assert!(spooled >= 60);
        let spool = Arc::new(Mutex::new(Spool::open(Some(d.path().into()), 1_000_000).unwrap()));
        let ob = onboard::spawn(spool.clone(), Robot::sim(), 200.0, resume, Arc::new(|| {}));
        let r = wait_report(&spool, 60).expect("the trial ends");
        if resume {
            assert_eq!(r.state, TrialState::Completed, "{r:?}");
            let Command::Start { cfg, path, .. } = start(9) else { unreachable!() };
            let whole = aros_agent::trial::run_trial_on(&cfg, &path, &mut |_| {}).unwrap();
            assert_eq!(r.total_samples, Some(whole.records.len() as u64), "the resumed trial has the uninterrupted one's samples");
        } else {
            assert_eq!((r.state, r.total_samples), (TrialState::Interrupted, Some(spooled)), "{r:?}");
        }
        drop(ob);
    }
}

#[test]
fn the_robot_is_localized_before_between_and_after_trials() {
    let spool = Arc::new(Mutex::new(Spool::open(None, 1_000_000).unwrap()));
    let parked = aros_agent::geometry::Pose::new(-3.0, 2.7, 1.2);
    let ob = onboard::spawn(spool.clone(), Robot::Sim { at: parked }, 50.0, false, Arc::new(|| {}));
    let live = || ob.live.lock().unwrap().clone();
    let deadline = Instant::now() + Duration::from_secs(10);
    while live().sensing.is_none_or(|s| s.rtk_fixed_s < 5.0) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Idle, switched on knowing nothing: the fix and the IMU's yaw find it.
    let l = live();
    let s = l.sensing.clone().expect("sensing while idle");
    assert_eq!((l.fix, l.trial_id), (4, None), "{l:?}");
    assert!(s.rtk_fixed_s >= 5.0 && s.imu_age_s.unwrap() < 0.2 && s.odometry_age_s.unwrap() < 0.2, "{s:?}");
    let est = aros_agent::geometry::Pose::new(l.x, l.y, l.theta);
    assert!(est.distance_to(&parked) < 0.1, "idle estimate {est:?}, parked at {parked:?}");
    // A trial from there: its first record's truth is where the robot was parked.
    ob.tx.send(start(3)).unwrap();
    let r = wait_report(&spool, 60).expect("the trial ends");
    assert!(matches!(r.state, TrialState::Completed | TrialState::Failed), "{r:?}");
    // After it, the robot stands where the trial left it, still localized.
    std::thread::sleep(Duration::from_millis(300));
    let after = live();
    assert_eq!(after.trial_id, None);
    assert!(after.sensing.is_some() && after.fix == 4, "{after:?}");
    assert!(aros_agent::geometry::Pose::new(after.x, after.y, 0.0).distance_to(&parked) > 1.0, "the robot moved in its trial: {after:?}");
    drop(ob);
}
