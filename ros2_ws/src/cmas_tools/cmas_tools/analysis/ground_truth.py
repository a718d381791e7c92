"""Which poses a run's figures rest on, and how far the robots' odometry drifted from the truth.

Every tracking and consensus figure of a run is computed from what the agents published, which
they computed from their ``odom``: the kinematic simulator's odometry is the true pose, the
``mujoco`` simulator's is integrated from the wheel encoders (:mod:`cmas_sim.odometry`) and drifts
when the wheels slip, and that simulator records each robot's true pose on
``/<robot>/ground_truth``. :func:`simulator_metrics` says which (``metrics.json``'s
``simulator``), and, with a ground truth, measures from the bag each robot's odometry drift
(``|odom - ground_truth|`` in the plane at the same stamps, and the heading's, at the end and at
worst) and the leader's RMS error by its true pose (the lap's and the second half's), beside the
ones by its odometry.
"""

from __future__ import annotations

import numpy as np

from cmas_common.angles import wrap_angle
from cmas_common.wire import yaw_from_quaternion_components
from cmas_tools.analysis.metrics import time_rms
from cmas_tools.analysis.team_series import TeamSeries
from cmas_tools.bag.reader import Bag, read_messages, topic_counts

#: What the figures rest on, by backend.
POSE_SOURCES = {
    "kinematic": "odom: the true pose (ideal unicycles)",
    "mujoco": "odom: the wheel-encoder odometry (the robots' own estimate); the true pose on ground_truth",
}


def simulator_lines(metrics: dict) -> list[str]:
    """What the figures rest on, the leader's true RMS and the drift, for a backend whose
    odometry is not the truth (the run's summary and the report say it alike; none for the
    kinematic simulator, whose figures are the truth's)."""
    simulator = metrics.get("simulator")
    if not simulator or simulator["backend"] == "kinematic":
        return []
    lines = [f"simulator {simulator['backend']}: figures from {simulator['pose_source']}"]
    true = simulator.get("leader_true") or {}
    if true:
        lines.append(
            f"leader RMS error by the true pose x {true['rms_x']:.4f} m, y {true['rms_y']:.4f} m (second half "
            f"{true['rms_x_second_half']:.4f} m, {true['rms_y_second_half']:.4f} m)"
        )
    drift = simulator.get("odometry_drift") or {}
    if drift:
        worst = max(drift, key=lambda r: drift[r]["max"])
        lines.append(
            "odometry drift from the true pose at the end: "
            + ", ".join(f"{r} {1e3 * d['final']:.1f} mm" for r, d in drift.items())
            + f"; at worst {1e3 * drift[worst]['max']:.1f} mm ({worst}); heading off by up to "
            + f"{1e3 * max(d['heading_max'] for d in drift.values()):.1f} mrad"
        )
    return lines


def simulator_metrics(bag: Bag, team: TeamSeries, simulator_stats: dict) -> dict:
    """``metrics.json``'s ``simulator``: the backend, what the figures rest on and, when the bag
    holds ``/<robot>/ground_truth``, the drift and the leader's true RMS ({} without a simulator)."""
    if not simulator_stats:
        return {}
    backend = simulator_stats.get("simulator", "kinematic")
    metrics: dict = {"backend": backend, "pose_source": POSE_SOURCES.get(backend, "odom")}
    topics = set(topic_counts(bag))
    robots = [r for r in team.agents if f"/{r}/ground_truth" in topics and f"/{r}/odom" in topics]
    if not robots:
        return metrics
    poses = _planar_poses(bag, [f"/{r}/{kind}" for r in robots for kind in ("odom", "ground_truth")])
    drift = {}
    for robot in robots:
        odom, truth = poses[f"/{robot}/odom"], poses[f"/{robot}/ground_truth"]
        common, i, j = np.intersect1d(odom[:, 0], truth[:, 0], return_indices=True)
        gap = np.hypot(*(odom[i, 1:3] - truth[j, 1:3]).T)
        heading = wrap_angle(odom[i, 3] - truth[j, 3])
        if len(common):
            drift[robot] = {
                "final": float(gap[-1]),
                "max": float(gap.max()),
                "heading_final": float(heading[-1]),
                "heading_max": float(np.abs(heading).max()),
                "samples": int(len(common)),
            }
    metrics["odometry_drift"] = drift
    if team.leader in robots:
        metrics["leader_true"] = _true_rms(team, poses[f"/{team.leader}/ground_truth"])
    return metrics


def _planar_poses(bag: Bag, topics: list[str]) -> dict[str, np.ndarray]:
    """Each nav_msgs/Odometry topic's (stamp, x, y, heading) rows, by stamp."""
    rows: dict[str, list] = {topic: [] for topic in topics}
    for message in read_messages(bag, topics):
        m = message.message
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        position, q = m.pose.pose.position, m.pose.pose.orientation
        heading = yaw_from_quaternion_components(q.x, q.y, q.z, q.w)
        rows[message.topic].append((round(stamp, 9), position.x, position.y, heading))
    return {topic: np.array(sorted(r), dtype=float).reshape(-1, 4) for topic, r in rows.items()}


def _true_rms(team: TeamSeries, truth: np.ndarray) -> dict:
    """The leader's world-frame RMS error in x and y by its true pose (over time, as the
    figures by its odometry), at the stamps its tracking errors and the ground truth share."""
    tracking = team.tracking
    _, i, j = np.intersect1d(np.round(tracking.t, 9), truth[:, 0], return_indices=True)
    if not len(i):
        return {}
    t, error = tracking.t[i], truth[j, 1:3] - tracking.reference[i, :2]
    rms, half = time_rms(t, error), time_rms(t, error, t_start=t[0] + 0.5 * (t[-1] - t[0]))
    return {
        "rms_x": float(rms[0]),
        "rms_y": float(rms[1]),
        "rms_x_second_half": float(half[0]),
        "rms_y_second_half": float(half[1]),
        "samples": int(len(i)),
    }
