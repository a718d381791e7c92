"""The latency floor of the runtime benchmark: the bare exchange of the paper mission, no cmas logic.

One ``source`` process publishes an Odometry to each of N robots at a fixed wall rate; one
``echo`` process per robot answers each odometry with a Twist on its ``cmd_vel`` and records its
reaction time (Twist send minus Odometry send, one clock); an optional ``sink`` process subscribes
to every topic (serialized, like the recorder) and only counts. The QoS, the executor and the spin
loop are the mission's own (``cmas_leader.ros_shell``), so the figure is what one rclpy process
per robot costs on this machine before any controller, recording or simulation runs.

    python floor_nodes.py source ROBOTS RATE DURATION [--readers K]
    python floor_nodes.py echo ROBOT OUT.json
    python floor_nodes.py sink ROBOTS
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from cmas_leader.ros_shell import DATA_QOS, PUBLISHED_QOS, run_node


def robot_names(count: int) -> list[str]:
    return [f"robot_{i}" for i in range(count)]


class Source(Node):
    """Publishes every robot's odometry at ``rate`` Hz (wall time) for ``duration`` seconds, once
    each odometry has ``readers`` matched readers; then sets ``done``."""

    def __init__(self, robots: int, rate: float, duration: float, readers: int, **kwargs):
        super().__init__("floor_source", **kwargs)
        self.pubs = [self.create_publisher(Odometry, f"/{r}/odom", PUBLISHED_QOS) for r in robot_names(robots)]
        self.readers, self.duration = readers, duration
        self.started = 0.0
        self.done = False
        self.create_timer(1.0 / rate, self.tick)

    def tick(self) -> None:
        if not self.started:
            if any(p.get_subscription_count() < self.readers for p in self.pubs):
                return
            self.started = time.monotonic()
            print("started", flush=True)
        if time.monotonic() - self.started > self.duration:
            print("done", flush=True)
            self.done = True
            return
        for p in self.pubs:
            msg = Odometry()
            ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            p.publish(msg)


class Echo(Node):
    """Answers each odometry with a Twist and records the reaction time."""

    def __init__(self, robot: str, out: str, **kwargs):
        super().__init__("floor_echo", namespace=robot, **kwargs)
        self.out = out
        self.cmd = self.create_publisher(Twist, "cmd_vel", PUBLISHED_QOS)
        self.create_subscription(Odometry, "odom", self.on_odom, DATA_QOS)
        self.latency_ms: list[float] = []

    def on_odom(self, msg: Odometry) -> None:
        sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.cmd.publish(Twist())
        self.latency_ms.append((time.time_ns() - sent) * 1e-6)

    def finish(self) -> None:
        lat = np.array(self.latency_ms or [np.nan])
        with open(self.out, "w") as f:
            json.dump({"samples": len(self.latency_ms), "p50_ms": float(np.percentile(lat, 50)),
                       "p99_ms": float(np.percentile(lat, 99))}, f)


class Sink(Node):
    """Subscribes to every odom and cmd_vel, serialized, and only counts (a recorder's load)."""

    def __init__(self, robots: int, **kwargs):
        super().__init__("floor_sink", **kwargs)
        self.count = 0
        for r in robot_names(robots):
            for topic, kind in ((f"/{r}/odom", Odometry), (f"/{r}/cmd_vel", Twist)):
                self.create_subscription(kind, topic, self.on_message, DATA_QOS, raw=True)

    def on_message(self, _data) -> None:
        self.count += 1


def main(argv: list[str]) -> int:
    role, args = argv[1], argv[2:]
    if role == "source":
        readers = int(args[args.index("--readers") + 1]) if "--readers" in args else 1
        return run_node(lambda **kw: Source(int(args[0]), float(args[1]), float(args[2]), readers, **kw), [argv[0]])
    if role == "echo":
        return run_node(lambda **kw: Echo(args[0], args[1], **kw), [argv[0]])
    if role == "sink":
        return run_node(lambda **kw: Sink(int(args[0]), **kw), [argv[0]])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
