"""A node process (cmas_common.runner) stopped by a signal that arrives while rclpy's C++ builds
the Python message one of its subscriptions takes: its handler only notes the stop, so the
process stops as from any SIGINT (its nodes finish, exit 0), with no exception lost in pybind11."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

SIGNAL_WHILE_TAKING = """
import signal, sys
from nav_msgs.msg import Odometry
from rclpy.node import Node
from cmas_common import runner

class Listens(runner.Managed, Node):
    def __init__(self, **kwargs):
        super().__init__("listens", **kwargs)
        self.heard = 0
        message = Odometry()  # built before the trap is set: only rclpy builds Odometry from here on
        publisher = self.create_publisher(Odometry, "odom", 10)
        self.create_subscription(Odometry, "odom", self.on_odom, 10)
        self.create_timer(0.01, lambda: publisher.publish(message))
        plain_init = Odometry.__init__

        def init_with_a_signal(msg, **fields):
            Odometry.__init__ = plain_init
            signal.raise_signal(signal.SIG)  # as if cmas run stopped the node now: the handler runs here
            plain_init(msg, **fields)

        Odometry.__init__ = init_with_a_signal

    def on_odom(self, msg):
        self.heard += 1

    def finish(self):
        print(f"finished after {self.heard} messages", flush=True)

sys.exit(runner.run_node(Listens, [sys.argv[0]]))
"""


@pytest.mark.processes
@pytest.mark.parametrize("executor_kind", ["events", "single"])
@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_while_a_message_is_taken_stops_the_node_cleanly(domain_id, tmp_path, executor_kind, signame):
    import os

    script = tmp_path / "signal_while_taking.py"
    script.write_text(SIGNAL_WHILE_TAKING.replace("signal.SIG)", f"signal.{signame})"))
    env = {**os.environ, "CMAS_EXECUTOR": executor_kind}
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    heard = re.search(r"finished after (\d+) messages", result.stdout)
    assert heard and int(heard[1]) >= 1, result.stdout + result.stderr  # the message being built arrived
    assert "Traceback" not in result.stderr and "RuntimeError" not in result.stderr, result.stderr
