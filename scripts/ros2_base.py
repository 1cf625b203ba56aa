"""The test robot base: a skid-steer on Eclipse Cyclone DDS, speaking ROS 2
(see ros2_peer.py, which runs it as `ros2_peer.py base ...`)."""
import argparse
import json
import math
import random
import signal
import socket
import sys
import threading
import time

import utm
from cyclonedds.core import Listener, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_msgs import (BatteryState, Header, Imu, NavSatFix, NavSatStatus, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist,
                       TwistStamped, TwistWithCovariance, Vector3)

SIMCOE = (42 + 51 / 60 + 30.4562 / 3600, -(80 + 15 / 60 + 56.1024 / 3600))
RATE = 200  # physics steps per second

out_lock = threading.Lock()


def emit(obj):
    with out_lock:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()


def stamp(t):
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def quat(yaw):
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def nmea_checksum(body):
    c = 0
    for b in body.encode():
        c ^= b
    return c


def gga(lat, lon, quality, t):
    tod = t % 86400
    hh, mm, ss = int(tod // 3600), int(tod % 3600 // 60), tod % 60
    la, lo = abs(lat), abs(lon)
    lat_s = f"{int(la):02d}{(la - int(la)) * 60:011.8f}"
    lon_s = f"{int(lo):03d}{(lo - int(lo)) * 60:011.8f}"
    body = (f"GNGGA,{hh:02d}{mm:02d}{ss:05.2f},{lat_s},{'N' if lat >= 0 else 'S'},{lon_s},{'E' if lon >= 0 else 'W'},"
            f"{quality},14,0.6,215.000,M,-34.0,M,1.0,0000")
    return f"${body}*{nmea_checksum(body):02X}"


def segment_distance(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    l2 = dx * dx + dy * dy
    u = 0.0 if l2 == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / l2))
    return math.hypot(px - (ax + u * dx), py - (ay + u * dy))


class NmeaServer:
    """GGA to every client on a loopback port, with some junk mixed in."""

    def __init__(self, port):
        self.clients = []
        self.lock = threading.Lock()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(4)
        self.sent = 0
        threading.Thread(target=self.accept, daemon=True).start()

    def accept(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            with self.lock:
                self.clients.append(c)

    def send(self, line):
        with self.lock:
            for c in list(self.clients):
                try:
                    c.sendall((line + "\r\n").encode())
                except OSError:
                    self.clients.remove(c)
        self.sent += 1


def main(argv):
    ap = argparse.ArgumentParser(prog="ros2_peer.py base")
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--start", type=float, nargs=3, required=True, metavar=("X", "Y", "THETA"))
    ap.add_argument("--origin", type=float, nargs=2, default=SIMCOE, metavar=("LAT", "LON"))
    ap.add_argument("--path", help="JSON list of [x, y]: measure cross-track error against it")
    ap.add_argument("--stamped", action="store_true", help="/cmd_vel is TwistStamped")
    ap.add_argument("--cmd-topic", default="/cmd_vel", help="the command's topic (default /cmd_vel)")
    ap.add_argument("--nmea-port", type=int, help="serve GGA on this loopback port instead of /fix")
    ap.add_argument("--duration", type=float, default=900.0)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    path = json.load(open(a.path)) if a.path else None
    e0, n0, zone, letter = utm.from_latlon(a.origin[0], a.origin[1])

    dp = DomainParticipant(a.domain)
    reliable = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
    odom_w = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=reliable)
    imu_w = DataWriter(dp, Topic(dp, "rt/imu/data", Imu), qos=best_effort)
    fix_w = None if a.nmea_port else DataWriter(dp, Topic(dp, "rt/fix", NavSatFix), qos=reliable)
    nmea = NmeaServer(a.nmea_port) if a.nmea_port else None
    battery_w = DataWriter(dp, Topic(dp, "rt/battery_state", BatteryState), qos=best_effort)

    cmd = {"v": 0.0, "w": 0.0, "at": 0.0, "n": 0}
    cmd_lock = threading.Lock()

    def on_cmd(reader):
        for m in reader.take(N=20):
            if not isinstance(m, cmd_type):
                continue  # an InvalidSample: the writer went away
            tw = m.twist if a.stamped else m
            now = time.time()
            with cmd_lock:
                cmd.update(v=tw.linear.x, w=tw.angular.z, at=time.monotonic(), n=cmd["n"] + 1)
            emit({"cmd": [tw.linear.x, tw.angular.z], "wall": now})

    cmd_type = TwistStamped if a.stamped else Twist
    cmd_topic = Topic(dp, "rt" + a.cmd_topic, cmd_type)
    cmd_reader = DataReader(dp, cmd_topic, qos=reliable, listener=Listener(on_data_available=on_cmd))  # noqa: F841 (kept alive)

    estimates = {"n": 0, "last": None}

    def on_estimate(reader):
        for m in reader.take(N=20):
            if not isinstance(m, Odometry):
                continue
            estimates["n"] += 1
            estimates["last"] = [m.header.frame_id, m.child_frame_id, m.pose.pose.position.x, m.pose.pose.position.y]

    est_topic = Topic(dp, "rt/aros/odometry", Odometry)
    est_reader = DataReader(dp, est_topic, qos=reliable, listener=Listener(on_data_available=on_estimate))  # noqa: F841 (kept alive)

    silent = set()

    def control():
        for line in sys.stdin:
            words = line.split()
            if len(words) == 2 and words[0] in ("silence", "resume"):
                (silent.add if words[0] == "silence" else silent.discard)(words[1])
                emit({"fault": line.strip()})

    threading.Thread(target=control, daemon=True).start()

    # State: truth pose, the wheels' rim speeds (lagged commands), slip.
    x, y, th = a.start
    v_rim = w_rim = 0.0
    slip = 0.04
    bias = 0.003
    stats = {"max_xtrack": 0.0, "sum_sq": 0.0, "n": 0, "odom": 0, "imu": 0, "fix": 0}
    stop = {"now": False}

    def finish(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, finish)
    signal.signal(signal.SIGINT, finish)
    emit({"ready": {"domain": a.domain, "gnss": "nmea" if nmea else "fix"}})
    t0 = time.monotonic()
    k = 0
    dt = 1.0 / RATE
    while not stop["now"] and k * dt < a.duration:
        k += 1
        target = t0 + k * dt
        pause = target - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        with cmd_lock:
            vc, wc = (cmd["v"], cmd["w"]) if time.monotonic() - cmd["at"] < 0.5 else (0.0, 0.0)  # cmd_vel_timeout 0.5 s
        # Motors: first-order lag (τ 0.15 s), limits of the platform.
        alpha = dt / 0.15
        v_rim += (max(-1.5, min(1.5, vc)) - v_rim) * alpha
        w_rim += (max(-2.0, min(2.0, wc)) - w_rim) * alpha
        # Ground: longitudinal slip wandering around 4 %, yaw skid 8 %, lateral skid from the ICR shift.
        slip += (0.04 - slip) * dt / 5.0 + 0.004 * math.sqrt(dt) * rng.gauss(0, 1)
        v = v_rim * (1.0 - slip)
        w = w_rim * 0.92
        vy = -0.05 * w
        x += (v * math.cos(th) - vy * math.sin(th)) * dt
        y += (v * math.sin(th) + vy * math.cos(th)) * dt
        th += w * dt
        wall = time.time()
        if k % 4 == 0 and "odom" not in silent:
            tw = Twist(linear=Vector3(v_rim + rng.gauss(0, 0.005), 0.0, 0.0), angular=Vector3(0.0, 0.0, w + rng.gauss(0, 0.01)))
            cov = [0.0] * 36
            cov[0], cov[35] = 1e-4, 4e-4
            odom_w.write(Odometry(header=Header(stamp=stamp(wall), frame_id="odom"), child_frame_id="base_link",
                                  pose=PoseWithCovariance(pose=Pose(position=Point(0.0, 0.0, 0.0), orientation=quat(0.0)), covariance=[0.0] * 36),
                                  twist=TwistWithCovariance(twist=tw, covariance=cov)))
            stats["odom"] += 1
        if k % 2 == 0 and "imu" not in silent:
            imu_w.write(Imu(header=Header(stamp=stamp(wall), frame_id="imu_link"), orientation=quat(th + rng.gauss(0, 0.005)),
                            orientation_covariance=[2.5e-5, 0, 0, 0, 2.5e-5, 0, 0, 0, 2.5e-5],
                            angular_velocity=Vector3(0.0, 0.0, w + bias + rng.gauss(0, 0.002)),
                            angular_velocity_covariance=[4e-6, 0, 0, 0, 4e-6, 0, 0, 0, 4e-6],
                            linear_acceleration=Vector3(0.0, 0.0, 9.81), linear_acceleration_covariance=[-1.0] + [0.0] * 8))
            stats["imu"] += 1
        if k % 40 == 20 and "fix" not in silent:
            lat, lon = utm.to_latlon(e0 + x + rng.gauss(0, 0.01), n0 + y + rng.gauss(0, 0.01), zone, letter)
            if nmea:
                nmea.send(gga(lat, lon, 4, wall))
                if k % 400 == 20:
                    nmea.send("$GPGSV,garbled")  # junk a receiver might send
                    nmea.send(gga(lat, lon, 4, wall)[:-2] + "00")  # a checksum error
            else:
                fix_w.write(NavSatFix(header=Header(stamp=stamp(wall), frame_id="gps"), status=NavSatStatus(status=2, service=1),
                                      latitude=lat, longitude=lon, altitude=215.0,
                                      position_covariance=[1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 4e-4], position_covariance_type=2))
            stats["fix"] += 1
        if k % 200 == 100:
            # 1 Hz, draining from 90 % at 0.01 % a second; 2 = discharging.
            battery_w.write(BatteryState(header=Header(stamp=stamp(wall), frame_id="base_link"), voltage=25.2, temperature=float("nan"),
                                         current=-8.0, charge=float("nan"), capacity=float("nan"), design_capacity=40.0,
                                         percentage=max(0.0, 0.9 - 1e-4 * k * dt), power_supply_status=2, power_supply_health=1,
                                         power_supply_technology=2, present=True, cell_voltage=[], cell_temperature=[],
                                         location="base", serial_number=""))
            stats["battery"] = stats.get("battery", 0) + 1
        if k % 40 == 0:
            d = None
            if path:
                d = min(segment_distance(x, y, *path[i], *path[i + 1]) for i in range(len(path) - 1))
                stats["max_xtrack"] = max(stats["max_xtrack"], d)
                stats["sum_sq"] += d * d
                stats["n"] += 1
            emit({"truth": [round(k * dt, 3), x, y, th], "v": v, "xtrack": d})
    with cmd_lock:
        commands = cmd["n"]
    n = max(stats["n"], 1)
    emit({"summary": {"max_xtrack": stats["max_xtrack"], "rms_xtrack": math.sqrt(stats["sum_sq"] / n), "commands": commands,
                      "odom": stats["odom"], "imu": stats["imu"], "fix": stats["fix"], "nmea": nmea.sent if nmea else 0,
                      "truth": [x, y, th], "estimates": estimates["n"], "last_estimate": estimates["last"]}})
