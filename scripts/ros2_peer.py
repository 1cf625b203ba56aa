#!/usr/bin/env python3
"""An independent ROS 2 peer for the bridge's tests: Eclipse Cyclone DDS
(PyPI `cyclonedds`), with the ROS 2 message types declared here from their
.msg definitions and ROS 2's DDS names (`rt/` topics,
`pkg::msg::dds_::Type_`). It is not a copy of our DDS code.

    python3 scripts/ros2_peer.py echo-odometry DOMAIN TOPIC COUNT TIMEOUT_S

prints `ready`, then each received nav_msgs/Odometry as one JSON line, and
exits after COUNT messages or TIMEOUT_S seconds.

    python3 scripts/ros2_peer.py base --domain D --start X Y THETA [options]

is a skid-steer robot base like a diff_drive_controller robot: it
subscribes /cmd_vel (Twist, or TwistStamped with --stamped), integrates a
skid-steer with wheel slip, yaw skid and noise at 200 Hz, and publishes
/odom at 50 Hz, /imu/data at 100 Hz and /fix at 5 Hz (or, with
--nmea-port, serves NMEA GGA on a loopback TCP port instead of /fix). Its
ground truth is its own, in the orchard's map frame (the UTM grid shifted
to --origin; PyPI `utm`). With --path FILE (a JSON list of [x, y]) it
measures its cross-track error against that polyline. It prints JSON
lines: `{"ready": ...}`, every received command (`cmd`, with the wall time
of arrival), its truth at 5 Hz, and a summary when it exits (SIGTERM,
SIGINT or --duration), with the count of the agent's /aros/odometry
estimates it received. Lines on stdin steer faults: `silence odom`,
`silence imu`, `resume odom`, `resume imu`."""
import json
import sys
import time
from dataclasses import asdict, dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int8, int32, uint8, uint16, uint32
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: array[float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: array[float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: array[float64, 9]


@dataclass
class NavSatStatus(IdlStruct, typename="sensor_msgs::msg::dds_::NavSatStatus_"):
    status: int8
    service: uint16


@dataclass
class NavSatFix(IdlStruct, typename="sensor_msgs::msg::dds_::NavSatFix_"):
    header: Header
    status: NavSatStatus
    latitude: float64
    longitude: float64
    altitude: float64
    position_covariance: array[float64, 9]
    position_covariance_type: uint8


def echo_odometry(domain, topic, count, timeout):
    dp = DomainParticipant(domain)
    tp = Topic(dp, "rt" + topic, Odometry)
    rd = DataReader(dp, tp, qos=Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10)))
    print("ready", flush=True)
    got, t0 = 0, time.time()
    while got < count and time.time() - t0 < timeout:
        for s in rd.take(N=10):
            print(json.dumps(asdict(s)), flush=True)
            got += 1
        time.sleep(0.01)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "echo-odometry":
        echo_odometry(int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), float(sys.argv[5]))
    elif len(sys.argv) > 1 and sys.argv[1] == "base":
        from ros2_base import main as base_main

        base_main(sys.argv[2:])
    else:
        sys.exit("usage: ros2_peer.py echo-odometry DOMAIN TOPIC COUNT TIMEOUT_S | base --domain D --start X Y THETA [...]")
