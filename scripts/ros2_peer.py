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
/odom at 50 Hz, /imu/data at 100 Hz, /fix at 5 Hz (or, with
--nmea-port, serves NMEA GGA on a loopback TCP port instead of /fix)
and /battery_state at 1 Hz. Its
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
from dataclasses import asdict

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_msgs import Odometry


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
