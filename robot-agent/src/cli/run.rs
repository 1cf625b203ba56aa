//! `aros-agent run`'s robot options: which robot, and for a ROS 2 base its
//! domain, topics and GNSS input. [`RobotArgs::robot`] checks them all,
//! naming the flag at fault, before anything connects.

use crate::agent::robot::Robot;
use crate::ros2::{BridgeConfig, GnssFeed, Ros2Bridge, Topics};
use crate::sensors::nmea_stream::GnssSource;

/// The robot options as given.
#[derive(Debug, Clone, Default)]
pub struct RobotArgs {
    /// `sim` or `ros2`.
    pub robot: String,
    pub time_scale: f64,
    /// ROS 2 domain (`ROS_DOMAIN_ID`).
    pub domain: Option<u16>,
    pub node_name: String,
    /// A JSON topic file, applied before the remaps.
    pub topics_file: Option<std::path::PathBuf>,
    /// `FROM:=TO` remaps.
    pub remaps: Vec<String>,
    pub cmd_vel_stamped: bool,
    /// `nmea+tcp://…` or `nmea+serial://…`.
    pub gnss: Option<String>,
    /// The simulated robot's parking pose, `X,Y,THETA` (map frame, m and rad).
    pub initial_pose: Option<String>,
}

/// What is wrong with the options; each names its flag.
#[derive(Debug, thiserror::Error)]
pub enum RunArgError {
    #[error("--robot `{0}`: expected sim (the mock robot) or ros2 (a ROS 2 base over DDS)")]
    Robot(String),
    #[error("--time-scale must be between 0.01 and 1000, got {0}")]
    TimeScale(f64),
    #[error("--time-scale {0}: a real robot runs in real time; leave it at 1")]
    RealTime(f64),
    #[error("--{0} applies to --robot ros2 only")]
    Ros2Only(&'static str),
    #[error("--initial-pose applies to --robot sim only: a real robot is where it is")]
    SimOnly,
    #[error("--initial-pose `{0}`: expected X,Y,THETA in the map frame (metres, metres, radians), three finite numbers")]
    InitialPose(String),
    #[error("--ros-domain-id {0}: ROS 2 domains are 0 to 232")]
    Domain(u16),
    #[error("--gnss: {0}")]
    Gnss(#[from] crate::sensors::nmea_stream::GnssSourceError),
    #[error("{0}")]
    Topics(#[from] crate::ros2::topics::TopicError),
    #[error("ROS 2: {0}")]
    Bridge(#[from] crate::ros2::Ros2Error),
}

impl RobotArgs {
    /// The topics: the defaults, then the file, then the remaps.
    pub fn topics(&self) -> Result<Topics, RunArgError> {
        let mut t = match &self.topics_file {
            Some(f) => Topics::from_file(f)?,
            None => Topics::default(),
        };
        for r in &self.remaps {
            t.remap(r)?;
        }
        t.cmd_vel_stamped |= self.cmd_vel_stamped;
        t.check()?;
        Ok(t)
    }

    /// The simulated robot's parking pose (the map's origin when not given).
    pub fn initial_pose(&self) -> Result<crate::geometry::Pose, RunArgError> {
        let Some(text) = &self.initial_pose else { return Ok(crate::geometry::Pose::default()) };
        let v: Vec<f64> = text.split(',').map(|p| p.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| RunArgError::InitialPose(text.clone()))?;
        match v[..] {
            [x, y, theta] if v.iter().all(|c| c.is_finite()) => Ok(crate::geometry::Pose::new(x, y, crate::geometry::wrap_angle(theta))),
            _ => Err(RunArgError::InitialPose(text.clone())),
        }
    }

    /// Checks every option without touching the network.
    pub fn check(&self) -> Result<(), RunArgError> {
        if !(self.time_scale.is_finite() && (0.01..=1000.0).contains(&self.time_scale)) {
            return Err(RunArgError::TimeScale(self.time_scale));
        }
        match self.robot.as_str() {
            "sim" => {
                self.initial_pose()?;
                let ros = [
                    ("gnss", self.gnss.is_some()),
                    ("remap", !self.remaps.is_empty()),
                    ("topics", self.topics_file.is_some()),
                    ("cmd-vel-stamped", self.cmd_vel_stamped),
                ];
                match ros.iter().find(|(_, given)| *given) {
                    Some((flag, _)) => Err(RunArgError::Ros2Only(flag)),
                    None => Ok(()),
                }
            }
            "ros2" => {
                if self.initial_pose.is_some() {
                    return Err(RunArgError::SimOnly);
                }
                if self.time_scale != 1.0 {
                    return Err(RunArgError::RealTime(self.time_scale));
                }
                if let Some(d) = self.domain.filter(|d| *d > 232) {
                    return Err(RunArgError::Domain(d));
                }
                if let Some(g) = &self.gnss {
                    g.parse::<GnssSource>()?;
                }
                self.topics().map(|_| ())
            }
            other => Err(RunArgError::Robot(other.into())),
        }
    }

    /// The robot, its bridge up for `ros2`.
    pub fn robot(&self) -> Result<Robot, RunArgError> {
        self.check()?;
        if self.robot == "sim" {
            return Ok(Robot::Sim { at: self.initial_pose()? });
        }
        let gnss = match &self.gnss {
            Some(g) => GnssFeed::Nmea(g.parse()?),
            None => GnssFeed::Topic,
        };
        let domain = self.domain.unwrap_or_else(crate::ros2::domain_from_env);
        if domain > crate::ros2::SAFE_DOMAIN_MAX {
            eprintln!(
                "aros-agent: ROS_DOMAIN_ID {domain} maps to UDP ports in Linux's ephemeral range; joining can fail when another socket holds one. ROS 2 advises 0 to {}",
                crate::ros2::SAFE_DOMAIN_MAX
            );
        }
        let cfg = BridgeConfig { domain, node_name: self.node_name.clone(), topics: self.topics()?, gnss };
        Ok(Robot::Ros2(Ros2Bridge::start(cfg)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(robot: &str) -> RobotArgs {
        RobotArgs { robot: robot.into(), time_scale: 1.0, node_name: "aros_agent".into(), ..Default::default() }
    }

    #[test]
    fn every_bad_option_is_named() {
        assert!(args("sim").check().is_ok());
        assert!(args("ros2").check().is_ok());
        assert!(args("husky").check().unwrap_err().to_string().contains("--robot `husky`"));
        let sim_gnss = RobotArgs { gnss: Some("nmea+tcp://reach:9001".into()), ..args("sim") };
        assert!(sim_gnss.check().unwrap_err().to_string().contains("--gnss applies to --robot ros2"));
        let fast = RobotArgs { time_scale: 25.0, ..args("ros2") };
        assert!(fast.check().unwrap_err().to_string().contains("--time-scale 25"));
        let bad_gnss = RobotArgs { gnss: Some("tcp://reach".into()), ..args("ros2") };
        assert!(bad_gnss.check().unwrap_err().to_string().starts_with("--gnss"));
        let bad_remap = RobotArgs { remaps: vec!["/odom=/x".into()], ..args("ros2") };
        assert!(bad_remap.check().unwrap_err().to_string().contains("/odom=/x"));
        let parked = RobotArgs { initial_pose: Some("-3.5, 2.7, 1.25".into()), ..args("sim") };
        assert!(matches!(parked.robot().unwrap(), Robot::Sim { at } if at.x == -3.5 && at.y == 2.7 && (at.theta - 1.25).abs() < 1e-12));
        for bad in ["1,2", "1,2,x", "1,2,3,4", "nan,0,0", ""] {
            let a = RobotArgs { initial_pose: Some(bad.into()), ..args("sim") };
            assert!(a.check().unwrap_err().to_string().starts_with(&format!("--initial-pose `{bad}`")), "{bad}");
        }
        let real = RobotArgs { initial_pose: Some("0,0,0".into()), ..args("ros2") };
        assert!(real.check().unwrap_err().to_string().contains("--robot sim only"));
        let domain = RobotArgs { domain: Some(300), ..args("ros2") };
        assert!(domain.check().unwrap_err().to_string().contains("--ros-domain-id 300"));
        let stamped = RobotArgs { cmd_vel_stamped: true, remaps: vec!["/cmd_vel:=/diff_drive_controller/cmd_vel".into()], ..args("ros2") };
        let t = stamped.topics().unwrap();
        assert!(t.cmd_vel_stamped && t.cmd_vel == "/diff_drive_controller/cmd_vel");
    }
}
