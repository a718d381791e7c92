"""A small team mission written straight to a bag with ``BagWriter``, as the recorder would.

The leader drives a circle, closing a tracking error that decays; one follower keeps an offset.
Each control step k (50 Hz) writes eight messages: /clock, and per robot odom, cmd_vel and state,
plus /leader/tracking_error: every topic ``cmas report`` reads. :func:`step_messages` gives the
messages of step k, so a test knows what a killed writer had written.

As a script, ``python team_bag.py FOLDER STEPS CHUNK_BYTES`` writes STEPS steps into a new bag
FOLDER with chunks of CHUNK_BYTES (never ended by time), prints ``written STEPS``, and waits,
without finishing the file, to be killed.
"""

from __future__ import annotations

import math
import signal
import sys
from pathlib import Path

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from cmas_msgs.msg import AgentState, TrackingError
from cmas_tools.bag.msg_definitions import type_hash
from cmas_tools.bag.writer import BagWriter, offered_qos_yaml

RATE = 50.0
START_NS = 1_700_000_000_000_000_000
INFINITE = {"sec": 9223372036, "nsec": 854775807}
QOS = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": INFINITE,
    "lifespan": INFINITE,
    "liveliness": "automatic",
    "liveliness_lease_duration": INFINITE,
    "avoid_ros_namespace_conventions": False,
}
ROBOTS = ("leader", "follower_1")
TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    **{f"/{r}/odom": "nav_msgs/msg/Odometry" for r in ROBOTS},
    **{f"/{r}/cmd_vel": "geometry_msgs/msg/Twist" for r in ROBOTS},
    **{f"/{r}/state": "cmas_msgs/msg/AgentState" for r in ROBOTS},
    "/leader/tracking_error": "cmas_msgs/msg/TrackingError",
}


def _stamp(header, t: float) -> None:
    header.stamp.sec = int(t)
    header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    header.frame_id = "world"


def step_messages(k: int) -> list[tuple[str, object]]:
    """The (topic, message) pairs of control step k, in the order they are written."""
    t = k / RATE
    ref_x, ref_y, ref_phi = 2.0 * math.cos(0.1 * t), 2.0 * math.sin(0.1 * t), 0.1 * t + math.pi / 2
    gap = 0.5 * math.exp(-0.5 * t)
    poses = {"leader": (ref_x, ref_y + gap, ref_phi), "follower_1": (ref_x + 2.0, ref_y, ref_phi - 0.05)}
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = int(t), int(round((t - int(t)) * 1e9))
    out: list[tuple[str, object]] = [("/clock", clock)]
    for index, robot in enumerate(ROBOTS):
        x, y, phi = poses[robot]
        odom = Odometry()
        _stamp(odom.header, t)
        odom.child_frame_id = f"{robot}/base_link"
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(phi / 2), math.cos(phi / 2)
        cmd = Twist()
        cmd.linear.x, cmd.angular.z = 0.2 + gap, 0.1
        state = AgentState(agent_id=robot, agent_index=index, x=x, y=y, heading=phi, speed=0.2 + gap, turn_rate=0.1)
        _stamp(state.header, t)
        state.consensus_heading, state.consensus_speed = phi, 0.2 + gap
        state.healthy, state.status = True, "ok"
        out += [(f"/{robot}/odom", odom), (f"/{robot}/cmd_vel", cmd), (f"/{robot}/state", state)]
    error = TrackingError(controller="convex", e_x=0.0, e_y=-gap, e_s=0.0, e_c=1.0)
    _stamp(error.header, t)
    error.x_ref, error.y_ref, error.heading_ref, error.v_ref, error.omega_ref = ref_x, ref_y, ref_phi, 0.2, 0.1
    error.zeta = [0.1, 0.2, -gap, 0.0, 1.0]
    error.v_b, error.omega_b, error.v_cmd, error.omega_cmd = gap, 0.0, 0.2 + gap, 0.1
    out.append(("/leader/tracking_error", error))
    return out


def message_times(k: int, i: int) -> tuple[int, int, int]:
    """(log time, publish time, sequence) of the i-th message of step k."""
    log = START_NS + int(k * 1e9 / RATE) + 1000 * i
    return log, log - 300, k


def write_steps(writer: BagWriter, steps: int) -> None:
    for topic, type_name in TOPICS.items():
        writer.add_topic(topic, type_name, offered_qos_yaml([QOS]), type_hash(type_name))
    for k in range(steps):
        for i, (topic, message) in enumerate(step_messages(k)):
            log, publish, sequence = message_times(k, i)
            writer.write(topic, serialize_message(message), log, publish, sequence=sequence)


def main(argv: list[str]) -> None:
    folder, steps, chunk = Path(argv[1]), int(argv[2]), int(argv[3])
    writer = BagWriter(folder, chunk_size=chunk, flush_interval_s=math.inf)
    write_steps(writer, steps)
    print(f"written {steps}", flush=True)
    signal.pause()  # mid-recording: the chunk in progress is not finished; the test kills us


if __name__ == "__main__":
    main(sys.argv)
