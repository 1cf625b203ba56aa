//! Readiness: whether a robot may start a trial on a path now. Each check
//! answers with its value, its limit and pass or fail, in words an
//! operator can act on ("pose 4.93 m from the path's start (limit 0.5 m)").
//!
//! Pure: [`evaluate`] reads the robot's latest live status (its pose, fix,
//! [`Sensing`](crate::localizer::Sensing) and health), the server's e-stop
//! latch and link state, the robot's [`RobotSettings`] and the path's first
//! pose. The server runs it for `GET /api/v1/robots/{id}/readiness` and
//! before every trial; the agent's approach to a start ends once it passes.

use crate::geometry::{wrap_angle, Pose};
use crate::link::LiveStatus;
use crate::robot_settings::RobotSettings;
use crate::sensors::gnss::FIX_RTK;
use serde::{Deserialize, Serialize};

/// What a check is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum CheckKind {
    /// The agent holds a link to the server.
    Link,
    /// No trial runs on the robot.
    Idle,
    /// No e-stop latch, on the server or the robot.
    Estop,
    /// An RTK fix held for `rtk_hold_s`.
    RtkFix,
    /// The EKF's position within `start_tolerance_m` of the path's start.
    StartPosition,
    /// The EKF's heading within `start_tolerance_deg` of the path's start.
    StartHeading,
    /// Wheel odometry heard within `sensor_timeout_s`.
    Odometry,
    /// The IMU heard within `sensor_timeout_s`.
    Imu,
    /// The GNSS receiver heard within `gnss_timeout_s`.
    Gnss,
    /// The spool is written without a fault.
    Spool,
    /// At least `min_disk_free_mb` free under the spool.
    Disk,
    /// The battery above `min_battery`, when the robot reports one.
    Battery,
}

/// One check's answer (`ReadinessCheck` in the OpenAPI document).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = ReadinessCheck))]
pub struct Check {
    pub check: CheckKind,
    pub pass: bool,
    /// The measured value, in `unit` (none when nothing was measured).
    pub value: Option<f64>,
    /// The limit it is held to, in `unit`.
    pub limit: Option<f64>,
    /// `s`, `m`, `deg`, `MB` or `fraction`; empty for yes/no checks.
    pub unit: String,
    /// The answer in words, value and limit included.
    pub message: String,
}

/// Every check's answer. (`RobotReadiness` in the OpenAPI document: the
/// service's own readiness, `/api/v1/health/ready`, is `Readiness`.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = RobotReadiness))]
pub struct Readiness {
    /// Every check passes.
    pub ready: bool,
    pub checks: Vec<Check>,
}

impl Readiness {
    /// The failing checks' messages, joined (for a refusal).
    pub fn failures(&self) -> String {
        self.checks.iter().filter(|c| !c.pass).map(|c| c.message.as_str()).collect::<Vec<_>>().join("; ")
    }
}

/// What the server knows of the robot besides its status.
#[derive(Debug, Clone, Copy)]
pub struct LinkState {
    pub online: bool,
    /// The server's e-stop latch.
    pub estop_latched: bool,
}

fn check(check: CheckKind, pass: bool, value: Option<f64>, limit: Option<f64>, unit: &str, message: String) -> Check {
    Check { check, pass, value, limit, unit: unit.into(), message }
}

fn yes_no(kind: CheckKind, pass: bool, message: impl Into<String>) -> Check {
    check(kind, pass, None, None, "", message.into())
}

/// A sensor's age against its timeout.
fn heard(kind: CheckKind, what: &str, age: Option<f64>, limit: f64) -> Check {
    match age {
        Some(a) => check(
            kind,
            a <= limit,
            Some(a),
            Some(limit),
            "s",
            if a <= limit { format!("{what} heard {a:.2} s ago (limit {limit} s)") } else { format!("{what} silent for {a:.1} s (limit {limit} s)") },
        ),
        None => check(kind, false, None, Some(limit), "s", format!("{what} never heard")),
    }
}

/// The checks for a trial on a path starting at `start`.
pub fn evaluate(live: Option<&LiveStatus>, link: LinkState, settings: &RobotSettings, start: Pose) -> Readiness {
    let mut c = Vec::with_capacity(12);
    c.push(yes_no(CheckKind::Link, link.online, if link.online { "agent online" } else { "the robot's agent is offline" }));
    let trial = live.and_then(|l| l.trial_id);
    c.push(yes_no(CheckKind::Idle, trial.is_none(), trial.map_or("no trial running".into(), |t| format!("trial {t} is running"))));
    let estop = link.estop_latched || live.is_some_and(|l| l.estop);
    c.push(yes_no(CheckKind::Estop, !estop, if estop { "e-stop latched; release it first" } else { "e-stop clear" }));
    let sensing = live.and_then(|l| l.sensing.as_deref());
    let Some((l, s)) = live.zip(sensing) else {
        let why = if live.is_none() { "no status from the robot yet" } else { "the agent reports no localization (an aros-agent older than this server)" };
        for kind in [CheckKind::RtkFix, CheckKind::StartPosition, CheckKind::StartHeading, CheckKind::Odometry, CheckKind::Imu, CheckKind::Gnss] {
            c.push(yes_no(kind, false, why));
        }
        push_health(&mut c, live, settings);
        return Readiness { ready: false, checks: c };
    };
    let hold = settings.rtk_hold_s;
    c.push(if l.fix != FIX_RTK {
        check(CheckKind::RtkFix, false, Some(0.0), Some(hold), "s", format!("no RTK fix (GGA quality {}: {})", l.fix, fix_name(l.fix)))
    } else {
        let ok = s.rtk_fixed_s >= hold;
        let m = if ok {
            format!("RTK fix held {:.1} s (needs {hold} s)", s.rtk_fixed_s)
        } else {
            format!("RTK fix held only {:.1} s (needs {hold} s)", s.rtk_fixed_s)
        };
        check(CheckKind::RtkFix, ok, Some(s.rtk_fixed_s), Some(hold), "s", m)
    });
    let pose = Pose::new(l.x, l.y, l.theta);
    let d = pose.distance_to(&start);
    let tol = settings.start_tolerance_m;
    c.push(check(CheckKind::StartPosition, d <= tol, Some(d), Some(tol), "m", format!("pose {d:.2} m from the path's start (limit {tol} m)")));
    let dh = wrap_angle(l.theta - start.theta).abs().to_degrees();
    let tol = settings.start_tolerance_deg;
    c.push(check(CheckKind::StartHeading, dh <= tol, Some(dh), Some(tol), "deg", format!("heading {dh:.1}° from the path's start (limit {tol}°)")));
    c.push(heard(CheckKind::Odometry, "wheel odometry", s.odometry_age_s, settings.sensor_timeout_s));
    c.push(heard(CheckKind::Imu, "the IMU", s.imu_age_s, settings.sensor_timeout_s));
    c.push(heard(CheckKind::Gnss, "the GNSS receiver", s.gnss_age_s, settings.gnss_timeout_s));
    push_health(&mut c, live, settings);
    Readiness { ready: c.iter().all(|c| c.pass), checks: c }
}

/// The spool, disk and battery checks, from the status's fault and health.
fn push_health(c: &mut Vec<Check>, live: Option<&LiveStatus>, settings: &RobotSettings) {
    let fault = live.and_then(|l| l.fault.as_deref());
    c.push(yes_no(CheckKind::Spool, fault.is_none(), fault.map_or("spool written without fault".into(), |f| format!("the robot reports a fault: {f}"))));
    let health = live.and_then(|l| l.health.as_deref());
    let min = settings.min_disk_free_mb;
    c.push(match health.and_then(|h| h.disk_free_bytes) {
        Some(b) => {
            let mb = b as f64 / 1e6;
            check(CheckKind::Disk, mb >= min, Some(mb), Some(min), "MB", format!("{mb:.0} MB free under the spool (needs {min} MB)"))
        }
        None => check(CheckKind::Disk, true, None, Some(min), "MB", "no disk under the spool (it is in memory)".into()),
    });
    let min = settings.min_battery;
    c.push(match health.and_then(|h| h.battery).and_then(|b| b.percentage) {
        Some(p) => check(CheckKind::Battery, p >= min, Some(p), Some(min), "fraction", format!("battery {:.0} % (needs {:.0} %)", 100.0 * p, 100.0 * min)),
        None => check(CheckKind::Battery, true, None, Some(min), "fraction", "no battery reported".into()),
    });
}

fn fix_name(q: u8) -> &'static str {
    match q {
        0 => "none",
        1 => "single",
        2 => "DGPS",
        4 => "RTK fixed",
        5 => "RTK float",
        _ => "other",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localizer::Sensing;

    fn live(x: f64, y: f64, theta: f64) -> LiveStatus {
        LiveStatus {
            x,
            y,
            theta,
            fix: 4,
            sensing: Some(Box::new(Sensing {
                rtk_fixed_s: 30.0,
                odometry_age_s: Some(0.05),
                imu_age_s: Some(0.05),
                gnss_age_s: Some(0.1),
                sigma_xy_m: 0.01,
                sigma_yaw_rad: 0.01,
            })),
            ..LiveStatus::idle()
        }
    }

    const UP: LinkState = LinkState { online: true, estop_latched: false };

    fn failing(r: &Readiness) -> Vec<CheckKind> {
        r.checks.iter().filter(|c| !c.pass).map(|c| c.check).collect()
    }

    #[test]
    fn a_robot_at_the_start_with_its_sensors_alive_is_ready() {
        let r = evaluate(Some(&live(0.1, -0.1, 0.05)), UP, &RobotSettings::default(), Pose::default());
        assert!(r.ready, "{r:?}");
        assert_eq!(r.checks.len(), 12);
    }

    #[test]
    fn every_failure_is_named_with_its_value_and_limit() {
        let mut l = live(4.93, 0.0, std::f64::consts::FRAC_PI_2);
        l.fix = 5;
        let s = l.sensing.as_mut().unwrap();
        s.imu_age_s = Some(3.2);
        s.gnss_age_s = None;
        l.health = Some(Box::new(crate::health::Health {
            battery: Some(crate::health::Battery { percentage: Some(0.15), voltage: None, current: None, charging: false }),
            disk_free_bytes: Some(20_000_000),
            ..Default::default()
        }));
        let r = evaluate(Some(&l), LinkState { online: true, estop_latched: true }, &RobotSettings::default(), Pose::default());
        assert!(!r.ready);
        use CheckKind::*;
        assert_eq!(failing(&r), vec![Estop, RtkFix, StartPosition, StartHeading, Imu, Gnss, Disk, Battery]);
        let msg = r.failures();
        for part in [
            "pose 4.93 m from the path's start (limit 0.5 m)",
            "heading 90.0° from the path's start (limit 15°)",
            "no RTK fix (GGA quality 5: RTK float)",
            "the IMU silent for 3.2 s (limit 0.5 s)",
            "the GNSS receiver never heard",
            "20 MB free under the spool (needs 100 MB)",
            "battery 15 % (needs 20 %)",
            "e-stop latched",
        ] {
            assert!(msg.contains(part), "`{part}` in {msg}");
        }
        let pos = r.checks.iter().find(|c| c.check == StartPosition).unwrap();
        assert_eq!((pos.value.map(|v| (v * 100.0).round() / 100.0), pos.limit, pos.unit.as_str()), (Some(4.93), Some(0.5), "m"));
    }

    #[test]
    fn a_short_rtk_hold_an_offline_robot_and_an_old_agent_are_not_ready() {
        let mut l = live(0.0, 0.0, 0.0);
        l.sensing.as_mut().unwrap().rtk_fixed_s = 2.0;
        let r = evaluate(Some(&l), UP, &RobotSettings::default(), Pose::default());
        assert_eq!(failing(&r), vec![CheckKind::RtkFix]);
        assert!(r.failures().contains("RTK fix held only 2.0 s (needs 5 s)"));
        let r = evaluate(Some(&l), UP, &RobotSettings { rtk_hold_s: 1.0, ..Default::default() }, Pose::default());
        assert!(r.ready);
        let r = evaluate(None, LinkState { online: false, estop_latched: false }, &RobotSettings::default(), Pose::default());
        assert!(failing(&r).contains(&CheckKind::Link) && r.failures().contains("no status from the robot yet"));
        l.sensing = None;
        let r = evaluate(Some(&l), UP, &RobotSettings::default(), Pose::default());
        assert!(r.failures().contains("reports no localization"));
    }

    #[test]
    fn the_heading_difference_wraps() {
        let r = evaluate(Some(&live(0.0, 0.0, 3.1)), UP, &RobotSettings::default(), Pose::new(0.0, 0.0, -3.1));
        assert!(r.ready, "{r:?}");
    }
}
