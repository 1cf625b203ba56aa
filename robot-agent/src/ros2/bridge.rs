//! `Ros2Bridge`: the agent's long-lived link to a ROS 2 base. One node on
//! `ROS_DOMAIN_ID` publishes the velocity command (reliable, keep last 10,
//! never blocking the loop) and the EKF estimate, and subscribes the base's
//! odometry, IMU and fix (sensor-data QoS: best effort, keep last 5, which
//! matches reliable and best-effort publishers alike). A reader thread keeps
//! the newest of each, stamped with its arrival on this machine's monotonic
//! clock (a base's header stamps come from another clock and are not
//! trusted for timing). With a direct GNSS input (`--gnss nmea+…`), GGA
//! sentences from the receiver replace `/fix`.
//!
//! Trials see the bridge through [`super::Ros2World`]; outside trials the
//! agent uses it to stop the base ([`Ros2Bridge::halt`],
//! [`Ros2Bridge::halt_for`]).

use super::convert::{self, Rejected};
use super::topics::Topics;
use super::{msgs, OdometryPublisher, Ros2Error, Ros2Node};
use crate::geometry::{Pose, Twist};
use crate::raw_input::RawMsg;
use crate::sensors::gnss::GnssObservation;
use crate::sensors::gnss_input::GnssInput;
use crate::sensors::imu::ImuSample;
use crate::sensors::nmea_stream::GnssSource;
use futures_util::StreamExt;
use ros2_client::qos::{History, WhenFull};
use ros2_client::{Publisher, QosProfile};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The motor period at which zero twists are repeated [s].
const HALT_PERIOD: Duration = Duration::from_millis(40);

/// A value and when it arrived.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped<T> {
    pub at: Instant,
    /// 1 for the first message of its kind, then counting.
    pub seq: u64,
    pub value: T,
}

/// Counts of what the bridge received and refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    pub odom: u64,
    pub imu: u64,
    pub fix: u64,
    pub battery: u64,
    /// GGA sentences from a direct GNSS input.
    pub gga: u64,
    /// Messages that could not be decoded or were refused ([`Rejected`]).
    pub rejected: u64,
    /// Commands the middleware did not take.
    pub publish_errors: u64,
    pub commands: u64,
}

/// The newest measurement of each kind.
#[derive(Debug, Default)]
pub struct BaseState {
    pub odom: Option<Stamped<Twist>>,
    pub imu: Option<Stamped<ImuSample>>,
    pub gnss: Option<Stamped<GnssObservation>>,
    pub battery: Option<Stamped<crate::health::Battery>>,
    /// The newest slot's message as it came, for the raw record.
    pub messages: Messages,
    pub stats: BridgeStats,
    /// The last refusal, for the operator.
    pub last_rejection: Option<String>,
}

/// The message each of [`BaseState`]'s slots was taken from (a GGA
/// sentence is its slot's own value).
#[derive(Debug, Default)]
pub struct Messages {
    pub odom: Option<msgs::Odometry>,
    pub imu: Option<msgs::Imu>,
    pub fix: Option<msgs::NavSatFix>,
    pub battery: Option<msgs::BatteryState>,
}

impl BaseState {
    fn reject(&mut self, what: &str, e: impl std::fmt::Display) {
        self.stats.rejected += 1;
        self.last_rejection = Some(format!("{what}: {e}"));
    }
}

fn stamp<T>(slot: &mut Option<Stamped<T>>, value: T) {
    let seq = slot.as_ref().map_or(1, |s| s.seq + 1);
    *slot = Some(Stamped { at: Instant::now(), seq, value });
}

/// Where the bridge's fixes come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GnssFeed {
    /// The base's `sensor_msgs/NavSatFix` topic.
    Topic,
    /// GGA straight from the receiver.
    Nmea(GnssSource),
}

/// How to reach the base.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    pub domain: u16,
    pub node_name: String,
    pub topics: Topics,
    pub gnss: GnssFeed,
}

enum CommandPublisher {
    Twist(Publisher<msgs::Twist>),
    Stamped(Publisher<msgs::TwistStamped>),
}

pub struct Ros2Bridge {
    topics: Topics,
    command: CommandPublisher,
    estimate: OdometryPublisher,
    state: Arc<Mutex<BaseState>>,
    /// When the bridge came up (the start of every sensor's silence).
    pub started: Instant,
    stop: Arc<AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
    _gnss_input: Option<GnssInput>,
    _node: Ros2Node,
}

impl Drop for Ros2Bridge {
    fn drop(&mut self) {
        self.halt();
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.reader.take() {
            let _ = t.join();
        }
    }
}

/// ROS 2's sensor-data profile (`rmw_qos_profile_sensor_data`).
fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth: 5 })
}

/// Reliable, keep last 10 (ROS 2's default), failing at once rather than
/// waiting when the send window is full.
fn command_qos() -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).history(History::KeepLast { depth: 10 })
}

/// A battery reading older than this is not reported.
pub const BATTERY_STALE: Duration = Duration::from_secs(30);

impl Ros2Bridge {
    /// Joins the domain, creates the topics and starts reading.
    pub fn start(cfg: BridgeConfig) -> Result<Arc<Self>, Ros2Error> {
        cfg.topics.check().map_err(|e| Ros2Error::Topic { topic: "(config)".into(), message: e.to_string() })?;
        let t = &cfg.topics;
        let mut node = Ros2Node::new(cfg.domain, &cfg.node_name)?;
        let command = if t.cmd_vel_stamped {
            CommandPublisher::Stamped(node.publisher(&t.cmd_vel, "geometry_msgs", "TwistStamped", &command_qos())?)
        } else {
            CommandPublisher::Twist(node.publisher(&t.cmd_vel, "geometry_msgs", "Twist", &command_qos())?)
        };
        let estimate = OdometryPublisher::new(&mut node, &t.estimate)?;
        let odom = node.subscription::<msgs::Odometry>(&t.odom, "nav_msgs", "Odometry", &sensor_qos())?;
        let imu = node.subscription::<msgs::Imu>(&t.imu, "sensor_msgs", "Imu", &sensor_qos())?;
        let battery = node.subscription::<msgs::BatteryState>(&t.battery, "sensor_msgs", "BatteryState", &sensor_qos())?;
        let fix = match cfg.gnss {
            GnssFeed::Topic => Some(node.subscription::<msgs::NavSatFix>(&t.fix, "sensor_msgs", "NavSatFix", &sensor_qos())?),
            GnssFeed::Nmea(_) => None,
        };
        let state = Arc::new(Mutex::new(BaseState::default()));
        let gnss_input = match cfg.gnss {
            GnssFeed::Nmea(source) => {
                let st = state.clone();
                Some(crate::sensors::gnss_input::spawn(source, move |gga| {
                    let mut s = st.lock().expect("bridge state lock");
                    s.stats.gga += 1;
                    stamp(&mut s.gnss, GnssObservation::Gga(gga));
                }))
            }
            GnssFeed::Topic => None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (st, sp) = (state.clone(), stop.clone());
        let topics = cfg.topics.clone();
        let reader = std::thread::Builder::new()
            .name("aros-ros2-read".into())
            .spawn(move || {
                let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
                rt.block_on(read(Inputs { odom, imu, fix, battery }, st, sp, topics));
            })
            .map_err(|e| Ros2Error::Domain { domain: cfg.domain, message: e.to_string() })?;
        Ok(Arc::new(Self {
            topics: cfg.topics,
            command,
            estimate,
            state,
            started: Instant::now(),
            stop,
            reader: Some(reader),
            _gnss_input: gnss_input,
            _node: node,
        }))
    }

    pub fn topics(&self) -> &Topics {
        &self.topics
    }

    /// The base's battery, if it published one within [`BATTERY_STALE`].
    pub fn battery(&self) -> Option<crate::health::Battery> {
        self.state().battery.as_ref().filter(|b| b.at.elapsed() < BATTERY_STALE).map(|b| b.value)
    }

    /// The newest measurements (locked briefly).
    pub fn state(&self) -> std::sync::MutexGuard<'_, BaseState> {
        self.state.lock().expect("bridge state lock")
    }

    /// Publishes one velocity command. A command the middleware does not
    /// take is counted; the next motor tick sends again.
    /// Publishes `cmd` on `/cmd_vel`, and returns the message as published.
    pub fn command(&self, cmd: Twist) -> RawMsg {
        let twist = convert::twist_msg(cmd);
        let (ok, sent) = match &self.command {
            CommandPublisher::Twist(p) => (p.publish(twist).is_ok(), RawMsg::CmdVel(twist)),
            CommandPublisher::Stamped(p) => {
                let header = msgs::Header { stamp: msgs::Time::from_secs(unix_now()), frame_id: self.topics.base_frame.clone() };
                let m = msgs::TwistStamped { header, twist };
                (p.publish(m.clone()).is_ok(), RawMsg::CmdVelStamped(m))
            }
        };
        let mut s = self.state();
        s.stats.commands += 1;
        if !ok {
            s.stats.publish_errors += 1;
        }
        sent
    }

    /// One zero twist, now.
    pub fn halt(&self) {
        let _ = self.command(Twist::ZERO);
    }

    /// Zero twists every motor period for `duration` (on SIGINT/SIGTERM,
    /// so the base stops even if it missed one).
    pub fn halt_for(&self, duration: Duration) {
        let end = Instant::now() + duration;
        loop {
            self.halt();
            let now = Instant::now();
            if now >= end {
                return;
            }
            std::thread::sleep(HALT_PERIOD.min(end - now));
        }
    }

    /// Publishes the EKF estimate on the estimate topic (`map` → `base_link`).
    pub fn publish_estimate(&self, pose: &Pose, twist: &Twist, var_xy: f64, var_yaw: f64) {
        if self.estimate.publish(unix_now(), pose, twist, var_xy, var_yaw).is_err() {
            self.state().stats.publish_errors += 1;
        }
    }
}

/// Seconds since the UNIX epoch, for message stamps.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The reader: the newest message of each kind into `state`, until `stop`.
/// The subscriptions the reader takes from.
struct Inputs {
    odom: ros2_client::Subscription<msgs::Odometry>,
    imu: ros2_client::Subscription<msgs::Imu>,
    fix: Option<ros2_client::Subscription<msgs::NavSatFix>>,
    battery: ros2_client::Subscription<msgs::BatteryState>,
}

async fn read(inputs: Inputs, state: Arc<Mutex<BaseState>>, stop: Arc<AtomicBool>, topics: Topics) {
    let Inputs { odom, imu, fix, battery } = inputs;
    let mut battery_s = std::pin::pin!(battery.async_stream());
    let mut odom_s = std::pin::pin!(odom.async_stream());
    let mut imu_s = std::pin::pin!(imu.async_stream());
    let mut fix_s = fix.as_ref().map(|f| Box::pin(f.async_stream()));
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let lock = || state.lock().expect("bridge state lock");
    while !stop.load(Ordering::Relaxed) {
        tokio::select! {
            Some(r) = odom_s.next() => {
                let mut s = lock();
                match r.map_err(|e| format!("{e:?}")).and_then(|(m, _)| convert::odometry_twist(&m).map(|v| (v, m)).map_err(|e: Rejected| e.to_string())) {
                    Ok((tw, m)) => { s.stats.odom += 1; stamp(&mut s.odom, tw); s.messages.odom = Some(m); }
                    Err(e) => s.reject(&topics.odom, e),
                }
            }
            Some(r) = imu_s.next() => {
                let mut s = lock();
                match r.map_err(|e| format!("{e:?}")).and_then(|(m, _)| convert::imu_sample(&m).map(|v| (v, m)).map_err(|e| e.to_string())) {
                    Ok((i, m)) => { s.stats.imu += 1; stamp(&mut s.imu, i); s.messages.imu = Some(m); }
                    Err(e) => s.reject(&topics.imu, e),
                }
            }
            Some(r) = async { match fix_s.as_mut() { Some(f) => f.next().await, None => std::future::pending().await } } => {
                let mut s = lock();
                match r.map_err(|e| format!("{e:?}")).and_then(|(m, _)| convert::navsat_observation(&m).map(|v| (v, m)).map_err(|e| e.to_string())) {
                    Ok((g, m)) => { s.stats.fix += 1; stamp(&mut s.gnss, g); s.messages.fix = Some(m); }
                    Err(e) => s.reject(&topics.fix, e),
                }
            }
            Some(r) = battery_s.next() => {
                let mut s = lock();
                match r.map_err(|e| format!("{e:?}")).and_then(|(m, _)| convert::battery(&m).map(|v| (v, m)).map_err(|e| e.to_string())) {
                    Ok((b, m)) => { s.stats.battery += 1; stamp(&mut s.battery, b); s.messages.battery = Some(m); }
                    Err(e) => s.reject(&topics.battery, e),
                }
            }
            _ = tick.tick() => {}
        }
    }
}
