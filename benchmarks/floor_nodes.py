"""The floor of the runtime benchmark: the paper mission's message exchange with no cmas logic.

A ``source`` process stands for the simulator: in lockstep like it, each control period it
publishes an Odometry to each of N robots and waits for every robot's Twist before the next one.
One ``echo`` process per robot stands for an agent: it answers each odometry with a Twist on its
``cmd_vel`` and computes nothing. ``benchmarks/bench_runtime.py`` adds cmas's own recorder and
measures latency from its bag exactly as for the mission. The QoS, the executor and the spin
loop are the mission's (``cmas_common.runner``), so the figures are what one rclpy process per
robot costs on this machine before any controller, consensus, state message or simulation runs.

    python floor_nodes.py source ROBOTS RATE DURATION --readers K
    python floor_nodes.py echo ROBOT
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from cmas_common.qos import DATA_QOS, PUBLISHED_QOS
from cmas_common.runner import Managed, run_node

MATCH_TIMEOUT_S = 60.0  # the source gives up if its readers and writers are not matched by then
COMMAND_WAIT_S = 1.0  # like the simulator's command_wait: a missing answer does not stall forever


def robot_names(count: int) -> list[str]:
    return [f"robot_{i}" for i in range(count)]


class Source(Managed, Node):
    """Lockstep odometry at ``rate`` Hz (wall time) for ``duration`` s, once each odometry has
    ``readers`` readers and each cmd_vel a writer; prints ``started`` and ``done``."""

    def __init__(self, robots: int, rate: float, duration: float, readers: int, **kwargs):
        super().__init__("floor_source", **kwargs)
        names = robot_names(robots)
        self.odom = [self.create_publisher(Odometry, f"/{r}/odom", PUBLISHED_QOS) for r in names]
        self.cmds = [
            self.create_subscription(Twist, f"/{r}/cmd_vel", lambda _m, i=i: self.on_cmd(i), DATA_QOS)
            for i, r in enumerate(names)
        ]
        self.readers, self.duration, self.period = readers, duration, 1.0 / rate
        self.awaiting: set[int] = set()
        self.started = self.next_due = self.published_at = 0.0
        self.match_deadline = time.monotonic() + MATCH_TIMEOUT_S
        self.done, self.exit_code = False, 0
        self.create_timer(min(self.period / 2.0, 0.01), self.tick)

    def matched(self) -> bool:
        return all(p.get_subscription_count() >= self.readers for p in self.odom) and all(
            s.get_publisher_count() >= 1 for s in self.cmds
        )

    def tick(self) -> None:
        if self.started:
            self.publish_if_due()
        elif self.matched():
            self.started = self.next_due = time.monotonic()
            print("started", flush=True)
            self.publish_if_due()
        elif time.monotonic() > self.match_deadline:
            print(f"floor source: not matched within {MATCH_TIMEOUT_S:g} s", file=sys.stderr, flush=True)
            self.done, self.exit_code = True, 1

    def on_cmd(self, i: int) -> None:
        self.awaiting.discard(i)
        self.publish_if_due()

    def publish_if_due(self) -> None:
        now = time.monotonic()
        if self.done or now < self.next_due or (self.awaiting and now - self.published_at < COMMAND_WAIT_S):
            return
        if now - self.started >= self.duration:
            print("done", flush=True)
            self.done = True
            return
        for p in self.odom:
            p.publish(Odometry())
        self.published_at, self.next_due = now, self.next_due + self.period
        self.awaiting = set(range(len(self.odom)))


class Echo(Managed, Node):
    """Answers each odometry with a Twist, nothing else."""

    def __init__(self, robot: str, **kwargs):
        super().__init__("floor_echo", namespace=robot, **kwargs)
        self.cmd = self.create_publisher(Twist, "cmd_vel", PUBLISHED_QOS)
        self.create_subscription(Odometry, "odom", lambda _m: self.cmd.publish(Twist()), DATA_QOS)


def main(argv: list[str]) -> int:
    role, args = (argv[1], argv[2:]) if len(argv) > 1 else ("", [])
    if role == "source" and len(args) == 5 and args[3] == "--readers":
        robots, rate, duration, readers = int(args[0]), float(args[1]), float(args[2]), int(args[4])
        return run_node(lambda **kw: Source(robots, rate, duration, readers, **kw), [argv[0]])
    if role == "echo" and len(args) == 1:
        return run_node(lambda **kw: Echo(args[0], **kw), [argv[0]])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv))
