"""A stand-in for an external simulator or for real robots, as a separate process (not cmas_sim).

    python tests/tools/standin_robots.py ROBOT [ROBOT ...] [--rate HZ] [--namespace-prefix P]

For each robot it publishes ``/<robot>/odom`` (nav_msgs/Odometry, frames ``<robot>/odom`` and
``<robot>/base_link`` as REP 105 names them) at ``--rate`` Hz, stamped with the wall clock (no
/clock, no use_sim_time), the pose integrated from ``/<robot>/cmd_vel`` in the robot's own
odometry frame, which starts at the robot's own origin (0, 0, 0), as a real robot's does. Topics
have the usual defaults (``create_publisher(..., 10)``: reliable, volatile, keep-last 10), as
ros_gz_bridge and the TurtleBot3 node have them. A command older than ``--cmd-timeout`` s (0.5,
diff_drive_controller's ``cmd_vel_timeout`` default) stops the robot. Nothing here is cmas code
but the unicycle integration (cmas_sim.kinematics), so the test drives cmas from outside.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from cmas_sim.kinematics import rk4_step


class StandinRobots(Node):
    def __init__(self, robots: list[str], rate: float, cmd_timeout: float):
        super().__init__("standin_robots")
        self.robots = robots
        self.cmd_timeout = cmd_timeout
        self.pose = {r: np.zeros(3) for r in robots}
        self.command = {r: (0.0, 0.0, -math.inf) for r in robots}  # v, omega, wall time received
        self.odom = {r: self.create_publisher(Odometry, f"/{r}/odom", 10) for r in robots}
        for r in robots:
            self.create_subscription(Twist, f"/{r}/cmd_vel", lambda m, r=r: self.on_cmd(r, m), 10)
        self.last = time.monotonic()
        self.create_timer(1.0 / rate, self.step)

    def on_cmd(self, robot: str, msg: Twist) -> None:
        self.command[robot] = (msg.linear.x, msg.angular.z, time.monotonic())

    def step(self) -> None:
        now = time.monotonic()
        dt, self.last = now - self.last, now
        stamp = self.get_clock().now().to_msg()
        for r in self.robots:
            v, omega, received = self.command[r]
            if now - received > self.cmd_timeout:
                v = omega = 0.0
            self.pose[r] = rk4_step(self.pose[r], v, omega, dt / 4, steps=4)
            x, y, yaw = (float(c) for c in self.pose[r])
            msg = Odometry()
            msg.header.stamp = stamp
            msg.header.frame_id = f"{r}/odom"
            msg.child_frame_id = f"{r}/base_link"
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(omega)
            self.odom[r].publish(msg)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("robots", nargs="+")
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--cmd-timeout", type=float, default=0.5)
    args = parser.parse_args(argv)
    rclpy.init()
    node = StandinRobots(args.robots, args.rate, args.cmd_timeout)
    print("standin: publishing odometry", flush=True)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
