"""``ros2 topic echo /leader/odom --once`` started mid-run prints a current message, not the oldest
of a deep history: the data topics are volatile (cmas_common.qos), and the run loses nothing
because its clock starts only once every writer-reader pair is matched (cmas_common.readiness).
The same run shows that only the recorder reads ``/clock``."""

from __future__ import annotations

import json
import subprocess
import time

import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from support import CMAS, PAPER, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.processes]


def echo_qos(node, topic: str) -> QoSProfile:
    """The QoS ``ros2 topic echo`` (Jazzy, ros2topic's ``choose_qos``) takes for ``topic``: the
    publishers' durability and reliability when they all offer the same, else volatile / reliable."""
    offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
    transient = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    best_effort = bool(offered) and all(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
    return QoSProfile(
        depth=10,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
    )


def test_a_late_echo_of_odometry_shows_the_present(tmp_path, domain_id, ros_context, executor):
    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    command = [str(CMAS), "run", "--scenario", str(PAPER), "--speed", "1", "--duration", "10", "--no-viz"]
    command += ["--domain-id", str(domain_id), "--out", str(out), "--progress", "off", "--allow-degraded"]
    command += ["--layout", "one-process"]  # the same topics and QoS as processes (test_layouts), less CPU
    with open(log, "w") as stdout_file:
        run = subprocess.Popen(command, stdout=stdout_file, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and "run: started" not in log.read_text() and run.poll() is None:
            time.sleep(0.1)
        assert "run: started" in log.read_text(), log.read_text()
        time.sleep(5.0)  # the mission is 5 s into its simulated time (real time)
        node = rclpy.create_node("late_echo", context=ros_context)
        executor.add_node(node)
        assert spin_until(executor, lambda: node.count_publishers("/leader/odom") > 0, 20)
        received = []
        node.create_subscription(Odometry, "/leader/odom", received.append, echo_qos(node, "/leader/odom"))
        assert spin_until(executor, lambda: bool(received), 20), "no odometry heard"
        first = received[0].header.stamp.sec + 1e-9 * received[0].header.stamp.nanosec
        assert first > 3.0, f"the first message a late echo gets is stamped {first:.2f} s: an old one"
        # the agents take their time from the odometry stamps: none of them is woken by /clock
        assert spin_until(executor, lambda: node.count_subscribers("/clock") > 0, 20), "no reader of /clock seen"
        spin_until(executor, lambda: False, 1.0)  # every endpoint of the run's participant discovered by now
        clock_readers = [info.node_name for info in node.get_subscriptions_info_by_topic("/clock")]
        assert clock_readers == ["recorder"], f"/clock is read by {clock_readers}, not by the recorder alone"
        _, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 0, stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["health"]["lost"] == {} and metrics["health"]["unsent"] == {}, "and the bag lost nothing"
