"""``cmas report``: figures and metrics from a bag alone, checked against an independent reading of
the raw messages (rosbags, not our reader); bad bags get one clear line and a non-zero exit."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from support import REPO_ROOT, SCENARIOS, assert_one_clear_error, cmas, copy_topics, in_process, truncated_copy

CMAS = REPO_ROOT / "scripts" / "cmas"
PAPER = SCENARIOS / "paper.yaml"
FIGURES = [
    "fig5_leader_path",
    "fig6_leader_states",
    "fig7_paths",
    "fig8_consensus",
    "tracking_error",
    "consensus_error",
]
ROBOTS = ["leader"] + [f"follower_{i}" for i in range(1, 6)]


@pytest.fixture(scope="module")
def report(run_folder, tmp_path_factory) -> tuple[Path, dict, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("report-out")
    result = cmas("report", run_folder / "bag", "--out", out)
    assert result.returncode == 0, result.stdout + result.stderr
    return out, json.loads((out / "metrics.json").read_text()), result


def rosbags_messages(bag: Path, topics: set[str]) -> dict[str, list]:
    """Decoded messages per topic, in order, read with rosbags (independent of cmas_tools.bag.reader)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = REPO_ROOT / "ros2_ws" / "src" / "cmas_msgs" / "msg"
    for name in ("AgentState", "TrackingError"):
        typestore.register(get_types_from_msg((msg_dir / f"{name}.msg").read_text(), f"cmas_msgs/msg/{name}"))
    out = {t: [] for t in topics}
    with AnyReader([bag], default_typestore=typestore) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, _, raw in reader.messages(connections=connections):
            out[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    return out


def stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.mark.ros
@pytest.mark.processes
def test_rms_equals_an_independent_computation(run_folder, report):
    _, metrics, _ = report
    raw = rosbags_messages(run_folder / "bag", {"/leader/state", "/leader/tracking_error", "/follower_3/state"})
    # The leader publishes its state and its tracking error once per decision, with one stamp; the
    # odometry watchdog's stops at the end of a run carry no pose (NaN) and answer no decision.
    pose = {}
    for s in raw["/leader/state"]:
        if math.isfinite(s.x) and math.isfinite(s.y):
            pose.setdefault(round(stamp(s), 9), (s.x, s.y))
    errors = raw["/leader/tracking_error"]
    t = np.array([stamp(e) for e in errors])
    dx = np.array([e.x_ref - pose[round(stamp(e), 9)][0] for e in errors])
    dy = np.array([e.y_ref - pose[round(stamp(e), 9)][1] for e in errors])
    assert len(t) == 251, "5 s at 50 Hz, both ends included"
    lead = metrics["leader"]

    def time_rms(v, t):  # the RMS over time, by the trapezoid rule (docs: every RMS is one)
        return math.sqrt(np.trapezoid(v**2, t) / (t[-1] - t[0]))

    assert lead["rms_x"] == pytest.approx(time_rms(dx, t), rel=1e-12)
    assert lead["rms_y"] == pytest.approx(time_rms(dy, t), rel=1e-12)
    late = t >= t[0] + 0.5 * (t[-1] - t[0])
    assert lead["rms_x_second_half"] == pytest.approx(time_rms(dx[late], t[late]), rel=1e-12)
    assert lead["rms_y_second_half"] == pytest.approx(time_rms(dy[late], t[late]), rel=1e-12)
    # ... and the run's own metrics.json (written by cmas run) holds the same figures
    recorded = json.loads((run_folder / "bag" / "metrics.json").read_text())
    assert recorded["leader"]["rms_x"] == lead["rms_x"] and recorded["leader"]["rms_y"] == lead["rms_y"]

    # a follower's final speed error: its last decision's consensus speed minus the leader's
    leader_speed = {round(stamp(s), 9): s.consensus_speed for s in raw["/leader/state"] if math.isfinite(s.x)}
    last = [s for s in raw["/follower_3/state"] if math.isfinite(s.x)][-1]
    expected = last.consensus_speed - leader_speed[round(stamp(last), 9)]
    assert metrics["followers"]["follower_3"]["final_speed_error"] == pytest.approx(expected, abs=1e-15)


@pytest.mark.ros
@pytest.mark.processes
def test_every_figure_is_written_and_not_empty(report):
    from matplotlib.image import imread

    out, metrics, result = report
    for name in FIGURES:
        path = out / f"{name}.png"
        assert path.is_file(), f"{name}.png missing"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000, f"{name}.png is suspiciously small"
        image = imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 300
        assert float(np.std(image[..., :3])) > 0.01, f"{name}.png is blank"
    assert set(metrics["figures"]) == set(FIGURES)
    summary = (out / "summary.md").read_text()
    assert "RMS x, whole run" in summary and "0.0145" in summary
    for name in FIGURES:
        assert f"({name}.png)" in summary
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "no temporary file left behind"
    assert "report: leader RMS x" in result.stdout
    assert "## Status\n\n**complete**" in summary and "| late_steps | 0 of 251 control steps |" in summary
    assert result.stdout.splitlines()[0] == "report: status: complete", "the status comes first"
    assert result.stdout.splitlines()[1].startswith("report: pace: "), "then its pace"
    assert "**pace**: " in summary


@pytest.mark.ros
@pytest.mark.processes
def test_metrics_hold_the_run_keys_and_more(report):
    _, metrics, _ = report
    lead = metrics["leader"]
    for key in (
        "rms_x",
        "rms_y",
        "rms_x_second_half",
        "rms_y_second_half",
        "settling_time",
        "settling_time_x",
        "settling_time_y",
        "peak_v",
        "peak_omega",
        "control_energy",
        "rms_heading",
        "zeta_clipped_fraction",
    ):
        assert key in lead, key
    assert lead["samples"] == 251 and lead["controller"] == "convex"
    assert lead["initial_position_error"] == pytest.approx(2.0, abs=1e-9), (
        "the leader starts at (2, 2), the reference at (2, 0)"
    )
    assert set(metrics["followers"]) == set(ROBOTS[1:])
    for fid, f in metrics["followers"].items():
        for key in (
            "final_speed_error",
            "final_heading_error",
            "speed_settling_time",
            "heading_lag",
            "heading_settling_time",
            "initial_offset",
            "final_offset",
            "peak_v",
            "control_energy",
        ):
            assert key in f, f"{fid}.{key}"
        assert f["watchdog_stops"] >= 0 and f["samples"] == 251
    # the graph's steady lag, omega_r (L + M)^-1 1: 0.1 rad for followers 1 and 2, 0.2 rad downstream
    assert metrics["followers"]["follower_1"]["predicted_heading_lag"] == pytest.approx(-0.1)
    assert metrics["followers"]["follower_5"]["predicted_heading_lag"] == pytest.approx(-0.2)
    # formation: follower 3 starts at (5, -1), the leader at (2, 2)
    assert metrics["followers"]["follower_3"]["initial_offset"] == pytest.approx([3.0, -3.0])
    assert set(metrics["latency"]) == set(ROBOTS)
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["status"] == "complete" and metrics["health"]["outcome"] == "complete", metrics["health"]
    assert "runtime" in metrics and "scenario" in metrics, "carried over from the run's metrics.json"
    assert {"max_abs_final_speed_error", "speed_settling_time", "heading_settling_time"} <= set(metrics["consensus"])


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.processes
def test_bad_bags_are_refused_in_one_line(run_folder, tmp_path, capsys):
    """The first through ``scripts/cmas``, the others through ``main`` in this process."""
    from cmas_tools.commands.report import main

    missing = tmp_path / "no-such-bag"
    assert_one_clear_error(cmas("report", missing), "report", str(missing), "does not exist")
    report = lambda *argv: in_process(capsys, main, *argv)  # noqa: E731

    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("this is not a bag\n")
    assert_one_clear_error(report(not_mcap), "report", "not an MCAP file")

    cut = truncated_copy(run_folder / "bag", tmp_path / "cut.mcap")
    line = assert_one_clear_error(report(cut, "--out", tmp_path / "r1"), "report", "truncated", "--allow-truncated")
    size = cut.stat().st_size
    assert f"of {size} bytes" in line and " messages (" in line, "says how much could be read"
    assert not (tmp_path / "r1").exists(), "nothing written for a refused bag"

    only_odometry = copy_topics(
        run_folder / "bag", tmp_path / "odom-only", {"/clock", "/leader/odom", "/leader/cmd_vel"}
    )
    assert_one_clear_error(report(only_odometry), "report", "tracking_error", "state")


@pytest.mark.ros
@pytest.mark.processes
def test_a_truncated_bag_can_be_reported_on_its_readable_part(run_folder, tmp_path):
    cut = truncated_copy(run_folder / "bag", tmp_path / "cut.mcap")
    result = cmas("report", cut, "--out", tmp_path / "r", "--allow-truncated")
    assert result.returncode == 0, result.stderr
    assert "truncated" in result.stderr
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert "truncated" in metrics and 0 < metrics["duration"] < 5.0
    assert metrics["status"] == "unknown", "a bare .mcap has no statistics of its run beside it"
    assert "report: status: unknown" in result.stdout
    assert all((tmp_path / "r" / f"{name}.png").stat().st_size > 10_000 for name in FIGURES)
