"""The QoS profiles of a run's data topics (odom, cmd_vel, state, tracking_error, /clock)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Subscriptions to the data topics of a run (odom, cmd_vel, state, tracking_error, /clock):
#: reliable, volatile, keep-last 10. Reliable because a follower's consensus input and the
#: recorded bag must not lose messages silently; a lost odometry or command is then a detected
#: fault (stale data), not noise. Keep-last 10 holds a few control periods of backlog without
#: unbounded memory. Volatile: an agent never receives old commands or states on joining late.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Publishers of those topics: reliable, volatile, keep-last 1000. A reliable writer only
#: resends what is still in its history: 1000 samples (20 s at 50 Hz) let a reader that falls
#: behind, such as the recorder of a run at full speed, catch up without losing a message, where
#: 10 would be overwritten. Volatile, so a late joiner (``ros2 topic echo`` started mid-run, which
#: takes the publishers' durability) gets the present, never the oldest of 1000 kept samples;
#: nothing is lost because a run's clock starts only once every writer-reader pair of its topics
#: is matched, on both sides (:mod:`cmas_common.readiness`).
PUBLISHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
