//! Reading a ROS 2 bag: an MCAP file, or a rosbag2 directory whose
//! `metadata.yaml` names MCAP files (rosbag2's SQLite storage is refused
//! with how to convert it). Messages are decoded from CDR by their ROS 2
//! type ([`crate::ros2_msgs`]): poses from `nav_msgs/msg/Odometry`,
//! `geometry_msgs/msg/PoseStamped` or `PoseWithCovarianceStamped`, twists
//! from `geometry_msgs/msg/Twist` or `TwistStamped`. Every failure names
//! the file, topic or message it is about.

use crate::geometry::{Pose, Twist};
use crate::ros2_msgs as msg;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A message: when it was logged [ns since the UNIX epoch] and its bytes.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub log_ns: u64,
    pub data: Vec<u8>,
}

/// A topic: its ROS 2 type, encoding and messages in log-time order.
#[derive(Debug, Clone)]
pub struct Topic {
    pub ty: String,
    pub encoding: String,
    pub messages: Vec<BagMessage>,
}

/// Every topic of a bag, by name, and its metadata records.
#[derive(Debug, Clone, Default)]
pub struct Bag {
    pub topics: BTreeMap<String, Topic>,
    /// MCAP metadata records: name → key → value (AROS's `aros.trial`,
    /// `aros.orchard`, `aros.software`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Why a bag could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: rosbag2 storage `{storage}` is not read here; convert the bag to MCAP (`ros2 bag convert`, storage_id mcap)")]
    Storage { path: String, storage: String },
    #[error("{path}: no MCAP files in this rosbag2 directory")]
    Empty { path: String },
    #[error("{path}: not a readable MCAP file: {message}")]
    Mcap { path: String, message: String },
    #[error("no topic `{topic}` in the bag; it has {available}")]
    NoTopic { topic: String, available: String },
    #[error("topic `{topic}` is `{found}`; expected {expected}")]
    Type { topic: String, found: String, expected: &'static str },
    #[error("topic `{topic}` is `{encoding}`-encoded; only cdr is read")]
    Encoding { topic: String, encoding: String },
    #[error("topic `{topic}`, message {index}: {message}")]
    Decode { topic: String, index: usize, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BagError + '_ {
    move |source| BagError::Io { path: path.display().to_string(), source }
}

/// The MCAP files of a rosbag2 directory: those `metadata.yaml` lists
/// (`relative_file_paths`), else every `*.mcap` in it, in name order.
fn files_of_directory(dir: &Path) -> Result<Vec<PathBuf>, BagError> {
    let meta = dir.join("metadata.yaml");
    let mut listed = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&meta) {
        let mut in_list = false;
        for line in text.lines() {
            let l = line.trim();
            if let Some(s) = l.strip_prefix("storage_identifier:") {
                let storage = s.trim().trim_matches(['"', '\'']).to_string();
                if storage != "mcap" {
                    return Err(BagError::Storage { path: meta.display().to_string(), storage });
                }
            }
            if l.starts_with("relative_file_paths:") {
                in_list = true;
                continue;
            }
            match l.strip_prefix("- ") {
                Some(f) if in_list => listed.push(dir.join(f.trim().trim_matches(['"', '\'']))),
                _ => in_list = in_list && l.is_empty(),
            }
        }
    }
    if listed.is_empty() {
        let mut found: Vec<PathBuf> =
            std::fs::read_dir(dir).map_err(io(dir))?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
        found.sort();
        listed = found;
    }
    if listed.is_empty() {
        return Err(BagError::Empty { path: dir.display().to_string() });
    }
    Ok(listed)
}

impl Bag {
    /// Reads the bag at `path` (an MCAP file or a rosbag2 directory).
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let files = if path.is_dir() { files_of_directory(path)? } else { vec![path.to_path_buf()] };
        let mut bag = Bag::default();
        for f in files {
            let bytes = std::fs::read(&f).map_err(io(&f))?;
            bag.add(&f.display().to_string(), &bytes)?;
        }
        for t in bag.topics.values_mut() {
            t.messages.sort_by_key(|m| m.log_ns);
        }
        Ok(bag)
    }

    /// Adds the messages of one MCAP file's `bytes` (named `path` in errors).
    pub fn add(&mut self, path: &str, bytes: &[u8]) -> Result<(), BagError> {
        let bad = |e: mcap::McapError| BagError::Mcap { path: path.to_string(), message: e.to_string() };
        for m in mcap::MessageStream::new(bytes).map_err(bad)? {
            let m = m.map_err(bad)?;
            let ty = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
            let t =
                self.topics.entry(m.channel.topic.clone()).or_insert_with(|| Topic { ty, encoding: m.channel.message_encoding.clone(), messages: Vec::new() });
            t.messages.push(BagMessage { log_ns: m.log_time, data: m.data.into_owned() });
        }
        for r in mcap::read::LinearReader::new(bytes).map_err(bad)? {
            if let mcap::records::Record::Metadata(m) = r.map_err(bad)? {
                self.metadata.entry(m.name).or_default().extend(m.metadata);
            }
        }
        Ok(())
    }

    /// The raw record in the bag ([`crate::raw_input`]): `/odom`,
    /// `/imu/data`, and the GNSS as `/nmea_sentence` (GGA, valid at its
    /// header stamp) or else `/fix` (valid at its arrival, as the live loop
    /// takes it). Times on the trial's clock: seconds after `t0_ns`, each
    /// message consumed at its log time. Topics the bag lacks are left out.
    pub fn raw_inputs(&self, t0_ns: u64) -> Result<Vec<crate::raw_input::RawInput>, BagError> {
        use crate::raw_input::{RawInput, RawMsg};
        let secs = |ns: u64| (ns as f64 - t0_ns as f64) * 1e-9;
        let stamp = |t: &msg::Time| (t.sec as f64 * 1e9 + t.nanosec as f64 - t0_ns as f64) * 1e-9;
        let mut out = Vec::new();
        let typed = |name: &str, ty: &'static str| -> Result<Option<&Topic>, BagError> {
            match self.topics.get(name) {
                None => Ok(None),
                Some(t) if short(&t.ty) == short(ty) => Ok(Some(t)),
                Some(t) => Err(BagError::Type { topic: name.into(), found: t.ty.clone(), expected: ty }),
            }
        };
        let mut push = |ns: u64, msg: RawMsg| out.push(RawInput { t: secs(ns), arrived: secs(ns), msg });
        if let Some(t) = typed("/odom", "nav_msgs/msg/Odometry")? {
            for (ns, m) in self.decode::<msg::Odometry>("/odom", t)? {
                push(ns, RawMsg::Odom(Box::new(m)));
            }
        }
        if let Some(t) = typed("/imu/data", "sensor_msgs/msg/Imu")? {
            for (ns, m) in self.decode::<msg::Imu>("/imu/data", t)? {
                push(ns, RawMsg::Imu(Box::new(m)));
            }
        }
        if let Some(t) = typed("/nmea_sentence", "nmea_msgs/msg/Sentence")? {
            for (ns, m) in self.decode::<msg::Sentence>("/nmea_sentence", t)? {
                push(ns, RawMsg::Gga { valid_t: stamp(&m.header.stamp), sentence: m.sentence });
            }
        } else if let Some(t) = typed("/fix", "sensor_msgs/msg/NavSatFix")? {
            for (ns, m) in self.decode::<msg::NavSatFix>("/fix", t)? {
                push(ns, RawMsg::Fix { valid_t: secs(ns), fix: m });
            }
        }
        out.sort_by(|a, b| a.t.total_cmp(&b.t));
        Ok(out)
    }

    /// The topic named `name`, or an error listing the ones there are.
    pub fn topic(&self, name: &str) -> Result<&Topic, BagError> {
        self.topics.get(name).ok_or_else(|| BagError::NoTopic {
            topic: name.to_string(),
            available: if self.topics.is_empty() {
                "none".into()
            } else {
                self.topics.iter().map(|(n, t)| format!("{n} ({})", t.ty)).collect::<Vec<_>>().join(", ")
            },
        })
    }

    fn decode<T: serde::de::DeserializeOwned>(&self, name: &str, t: &Topic) -> Result<Vec<(u64, T)>, BagError> {
        if t.encoding != "cdr" {
            return Err(BagError::Encoding { topic: name.to_string(), encoding: t.encoding.clone() });
        }
        t.messages
            .iter()
            .enumerate()
            .map(|(i, m)| {
                msg::from_cdr::<T>(&m.data).map(|v| (m.log_ns, v)).map_err(|e| BagError::Decode { topic: name.to_string(), index: i, message: e.to_string() })
            })
            .collect()
    }

    /// The poses on `name` [log ns, map-frame pose], whatever their frame.
    pub fn poses(&self, name: &str) -> Result<Vec<(u64, Pose)>, BagError> {
        let t = self.topic(name)?;
        let pose = |p: &msg::Pose| Pose::new(p.position.x, p.position.y, p.orientation.yaw());
        match short(&t.ty).as_str() {
            "nav_msgs/Odometry" => Ok(self.decode::<msg::Odometry>(name, t)?.into_iter().map(|(ns, o)| (ns, pose(&o.pose.pose))).collect()),
            "geometry_msgs/PoseStamped" => Ok(self.decode::<msg::PoseStamped>(name, t)?.into_iter().map(|(ns, p)| (ns, pose(&p.pose))).collect()),
            "geometry_msgs/PoseWithCovarianceStamped" => {
                Ok(self.decode::<msg::PoseWithCovarianceStamped>(name, t)?.into_iter().map(|(ns, p)| (ns, pose(&p.pose.pose))).collect())
            }
            _ => Err(BagError::Type {
                topic: name.into(),
                found: t.ty.clone(),
                expected: "nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped or geometry_msgs/msg/PoseWithCovarianceStamped",
            }),
        }
    }

    /// The twists on `name` [log ns, (v, ω)] (an Odometry's is its twist).
    pub fn twists(&self, name: &str) -> Result<Vec<(u64, Twist)>, BagError> {
        let t = self.topic(name)?;
        let tw = |t: &msg::Twist| Twist::new(t.linear.x, t.angular.z);
        match short(&t.ty).as_str() {
            "geometry_msgs/Twist" => Ok(self.decode::<msg::Twist>(name, t)?.into_iter().map(|(ns, m)| (ns, tw(&m))).collect()),
            "geometry_msgs/TwistStamped" => Ok(self.decode::<msg::TwistStamped>(name, t)?.into_iter().map(|(ns, m)| (ns, tw(&m.twist))).collect()),
            "nav_msgs/Odometry" => Ok(self.decode::<msg::Odometry>(name, t)?.into_iter().map(|(ns, o)| (ns, tw(&o.twist.twist))).collect()),
            _ => Err(BagError::Type { topic: name.into(), found: t.ty.clone(), expected: "geometry_msgs/msg/Twist or geometry_msgs/msg/TwistStamped" }),
        }
    }

    /// AROS's own tracking-error messages on `name`, if the bag has them.
    pub fn tracking_errors(&self, name: &str) -> Result<Option<Vec<(u64, msg::TrackingError)>>, BagError> {
        match self.topics.get(name) {
            Some(t) if short(&t.ty) == "aros_msgs/TrackingError" => self.decode(name, t).map(Some),
            _ => Ok(None),
        }
    }
}

/// `pkg/msg/Type` as `pkg/Type` (both spellings occur in bags).
fn short(ty: &str) -> String {
    ty.replacen("/msg/", "/", 1)
}
