"""A stand-in for an external simulator or for real robots, as a separate process (not cmas_sim).

    python tests/tools/standin_robots.py ROBOT [ROBOT ...] [--rate HZ] [--cmd-timeout S]
        [--stamped ROBOT ...] [--wall X [--scan-rate HZ]] [--report FILE]

For each robot it publishes ``/<robot>/odom`` (nav_msgs/Odometry, frames ``<robot>/odom`` and
``<robot>/base_link`` as REP 105 names them) at ``--rate`` Hz, stamped with the wall clock (no
/clock, no use_sim_time), the pose integrated from ``/<robot>/cmd_vel`` in the robot's own
odometry frame, which starts at the robot's own origin (0, 0, 0), as a real robot's does. Topics
have the usual defaults (``create_publisher(..., 10)``: reliable, volatile, keep-last 10), as
ros_gz_bridge and the TurtleBot3 node have them. A command older than ``--cmd-timeout`` s (0.5,
diff_drive_controller's ``cmd_vel_timeout`` default) stops the robot. Nothing here is cmas code
but the unicycle integration (cmas_sim.kinematics), so the test drives cmas from outside.

A robot named by ``--stamped`` takes geometry_msgs/TwistStamped on its cmd_vel, as ROS 2 Jazzy's
diff_drive_controller does: a command's age is that of its header stamp (a zero stamp is taken
as now), and a command older than ``--cmd-timeout`` on arrival is ignored.

With ``--wall X`` each robot also sees a straight wall, the line x = X of its own odometry frame
(nothing stops a robot at it: the wall is only seen), in ``/<robot>/scan`` (sensor_msgs/LaserScan
in ``<robot>/base_link``, the scanner at the robot's centre facing ahead, like a TurtleBot3's LDS:
360 beams over a full turn from angle 0, range_min 0.12 m, range_max 3.5 m), published at
``--scan-rate`` Hz (10) from the pose just integrated, with the same stamp as that pose's
odometry: each beam's range is the distance along it to the line, inf where the beam does not
hit it within [range_min, range_max]. ``--report FILE`` writes, on exit (SIGINT), a JSON object
with per robot its largest x reached in its odometry frame (``max_x``), its final pose
(``pose``: [x, y, yaw]), the commands it took (``commands``) and ignored as too old
(``ignored``), and the frame_ids of its TwistStamped commands (``frame_ids``). SIGINT ends it with
exit status 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import LaserScan

from cmas_sim.kinematics import rk4_step

BEAMS = 360
RANGE_MIN, RANGE_MAX = 0.12, 3.5  # m, a TurtleBot3 LDS's


def wall_ranges(pose, wall_x: float) -> list[float]:
    """The ranges of BEAMS beams from ``pose`` = (x, y, yaw) (beam k at yaw + 2 pi k / BEAMS) to
    the line x = ``wall_x``; inf where a beam does not meet it within [RANGE_MIN, RANGE_MAX]."""
    x, _, yaw = (float(c) for c in pose)
    cos = np.cos(yaw + 2.0 * math.pi * np.arange(BEAMS) / BEAMS)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wall_x - x) / cos
    hit = np.isfinite(t) & (t >= RANGE_MIN) & (t <= RANGE_MAX)
    return [float(r) for r in np.where(hit, t, math.inf)]


class StandinRobots(Node):
    def __init__(
        self,
        robots: list[str],
        rate: float,
        cmd_timeout: float,
        wall: float | None = None,
        scan_rate: float = 10.0,
        stamped: tuple[str, ...] = (),
    ):
        super().__init__("standin_robots")
        self.robots = robots
        self.cmd_timeout = cmd_timeout
        self.wall = wall
        self.scan_period = 1.0 / scan_rate
        self.next_scan = -math.inf
        self.pose = {r: np.zeros(3) for r in robots}
        self.max_x = {r: 0.0 for r in robots}
        self.command = {r: (0.0, 0.0, -math.inf) for r in robots}  # v, omega, monotonic time it was given
        self.taken = {r: 0 for r in robots}
        self.ignored = {r: 0 for r in robots}
        self.frame_ids: dict[str, set[str]] = {r: set() for r in robots}
        self.odom = {r: self.create_publisher(Odometry, f"/{r}/odom", 10) for r in robots}
        self.scan = {r: self.create_publisher(LaserScan, f"/{r}/scan", 10) for r in robots} if wall is not None else {}
        for r in robots:
            kind = TwistStamped if r in stamped else Twist
            self.create_subscription(kind, f"/{r}/cmd_vel", lambda m, r=r: self.on_cmd(r, m), 10)
        self.last = time.monotonic()
        self.create_timer(1.0 / rate, self.step)

    def on_cmd(self, robot: str, msg) -> None:
        given = time.monotonic()
        if isinstance(msg, TwistStamped):  # diff_drive_controller's rule: the stamp says how old it is
            self.frame_ids[robot].add(msg.header.frame_id)
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            given -= time.time() - stamp if stamp else 0.0
            if time.monotonic() - given > self.cmd_timeout:
                self.ignored[robot] += 1
                return
            msg = msg.twist
        self.taken[robot] += 1
        self.command[robot] = (msg.linear.x, msg.angular.z, given)

    def step(self) -> None:
        now = time.monotonic()
        dt, self.last = now - self.last, now
        stamp = self.get_clock().now().to_msg()
        scanning = self.wall is not None and now >= self.next_scan
        if scanning:  # the next one a period on (from now, after a late step)
            self.next_scan += self.scan_period
            if self.next_scan <= now:
                self.next_scan = now + self.scan_period
        for r in self.robots:
            v, omega, received = self.command[r]
            if now - received > self.cmd_timeout:
                v = omega = 0.0
            self.pose[r] = rk4_step(self.pose[r], v, omega, dt / 4, steps=4)
            x, y, yaw = (float(c) for c in self.pose[r])
            self.max_x[r] = max(self.max_x[r], x)
            msg = Odometry()
            msg.header.stamp = stamp
            msg.header.frame_id = f"{r}/odom"
            msg.child_frame_id = f"{r}/base_link"
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(omega)
            self.odom[r].publish(msg)
            if scanning:
                self.publish_scan(r, stamp)

    def publish_scan(self, robot: str, stamp) -> None:
        assert self.wall is not None
        msg = LaserScan()
        msg.header.stamp = stamp
        msg.header.frame_id = f"{robot}/base_link"
        msg.angle_min, msg.angle_increment = 0.0, 2.0 * math.pi / BEAMS
        msg.angle_max = msg.angle_min + (BEAMS - 1) * msg.angle_increment
        msg.scan_time = self.scan_period
        msg.range_min, msg.range_max = RANGE_MIN, RANGE_MAX
        msg.ranges = wall_ranges(self.pose[robot], self.wall)
        self.scan[robot].publish(msg)

    def report(self) -> dict:
        """Per robot the largest x reached and the final pose, in its odometry frame, and its commands."""
        return {
            r: {
                "max_x": self.max_x[r],
                "pose": [float(c) for c in self.pose[r]],
                "commands": self.taken[r],
                "ignored": self.ignored[r],
                "frame_ids": sorted(self.frame_ids[r]),
            }
            for r in self.robots
        }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("robots", nargs="+")
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--cmd-timeout", type=float, default=0.5)
    parser.add_argument("--wall", type=float, default=None, help="x of a wall each robot scans (its odometry frame)")
    parser.add_argument("--scan-rate", type=float, default=10.0)
    parser.add_argument("--report", type=Path, default=None, help="a JSON file written on exit")
    parser.add_argument("--stamped", action="append", default=[], help="a robot that takes TwistStamped")
    args = parser.parse_args(argv)
    rclpy.init()
    node = StandinRobots(args.robots, args.rate, args.cmd_timeout, args.wall, args.scan_rate, tuple(args.stamped))
    print(
        "standin: publishing odometry" + (f" and scans of the wall x = {args.wall}" if args.wall is not None else ""),
        flush=True,
    )
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT: rclpy's handler shuts the context down
    finally:
        if args.report is not None:
            args.report.write_text(json.dumps(node.report(), indent=2) + "\n")
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
