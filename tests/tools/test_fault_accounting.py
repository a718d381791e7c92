"""A restarted agent counted process by process, and its fault's figures from the bag.

``cmas run --respawn`` restarts a dead agent; the successor's statistics hold only what the
successor sent. A bag written as the recorder would (``team_bag``) with follower_1's process
killed and restarted shows that its messages are checked against its successor's alone, so a loss
after the restart is seen (it used to be hidden by the dead process's messages), and that its
death, return and missing steps come from where one process's states end and the next's begin.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from cmas_tools.analysis.run_metrics import publisher_runs, read_team, restart_gaps, team_metrics
from cmas_tools.analysis.run_status import exit_code, status_lines
from cmas_tools.analysis.team_series import AgentSeries, LeaderTracking, TeamSeries, fault_rejoins
from cmas_tools.bag.msg_definitions import type_hash
from cmas_tools.bag.reader import open_bag
from cmas_tools.bag.writer import BagWriter, offered_qos_yaml
from team_bag import QOS, RATE, TOPICS, message_times, step_messages

STEPS, DEATH, BACK = 300, 100, 110  # follower_1's first process publishes steps < DEATH, its successor from BACK
ROBOT = "follower_1"


def write_restarted_bag(folder, lost_after_restart: int = 0) -> dict[str, int]:
    """The team bag with follower_1 dead in [DEATH, BACK) and restarted (its sequence numbers from
    1 again); the first ``lost_after_restart`` of each of its successor's topics' messages after
    step BACK + 50 left out, as a recorder that missed them. Returns what the successor sent."""
    writer = BagWriter(folder)
    for topic, type_name in TOPICS.items():
        writer.add_topic(topic, type_name, offered_qos_yaml([QOS]), type_hash(type_name))
    sent: dict[str, int] = {}
    for k in range(STEPS):
        for i, (topic, message) in enumerate(step_messages(k)):
            log, publish, sequence = message_times(k, i)
            if topic.startswith(f"/{ROBOT}/") and not topic.endswith("/odom"):
                if DEATH <= k < BACK:
                    continue
                if k >= BACK:
                    sequence = k - BACK + 1  # the successor numbers its messages from 1
                    sent[topic] = sent.get(topic, 0) + 1
                    if BACK + 50 <= k < BACK + 50 + lost_after_restart:
                        continue
            writer.write(topic, serialize_message(message), log, publish, sequence=sequence)
    writer.close()
    return sent


def write_stats(folder, successor_sent: dict[str, int]) -> None:
    """Statistics as the nodes write them: the simulator's, the leader's and the successor's."""
    folder.mkdir()
    simulator = {
        "published": {"/clock": STEPS, "/leader/odom": STEPS, f"/{ROBOT}/odom": STEPS},
        "sim_time": (STEPS - 1) / RATE,
        "completed": True,
        "speed": 0.0,
        "commands_received": {"leader": STEPS, ROBOT: STEPS - (BACK - DEATH)},
        "commands_missing": {"leader": 0, ROBOT: BACK - DEATH},
        "control_steps": STEPS,
        "late_steps": 0,
    }
    leader = {"published": {"/leader/cmd_vel": STEPS, "/leader/state": STEPS, "/leader/tracking_error": STEPS}}
    (folder / "simulator.json").write_text(json.dumps(simulator))
    (folder / "leader.json").write_text(json.dumps(leader))
    (folder / f"{ROBOT}.json").write_text(json.dumps({"published": successor_sent}))


def metrics_of(tmp_path, lost_after_restart: int) -> dict:
    sent = write_restarted_bag(tmp_path / "bag", lost_after_restart)
    write_stats(tmp_path / "stats", sent)
    bag = open_bag(tmp_path / "bag")
    fault = {"node": ROBOT, "died_at": (DEATH + 3) / RATE, "how": "killed", "restarted_at": (DEATH + 5) / RATE}
    return team_metrics(bag, read_team(bag), tmp_path / "stats", "complete", [fault])


def test_publisher_runs_split_a_topic_where_its_sequence_numbers_start_again(tmp_path):
    write_restarted_bag(tmp_path / "bag")
    bag = open_bag(tmp_path / "bag")
    assert publisher_runs(bag, f"/{ROBOT}/state") == [(0, DEATH - 1), (DEATH, STEPS - (BACK - DEATH) - 1)]
    assert publisher_runs(bag, "/leader/state") == [(0, STEPS - 1)], "one process, one run"
    (gap,) = restart_gaps(bag, ROBOT)
    assert gap == pytest.approx(((DEATH - 1) / RATE, BACK / RATE))
    assert restart_gaps(bag, "leader") == []


def test_a_recovered_follower_is_counted_by_its_successor_alone(tmp_path):
    metrics = metrics_of(tmp_path, lost_after_restart=0)
    recording, health = metrics["recording"], metrics["health"]
    assert recording["lost"] == {} and recording["unsent"] == {}
    assert recording["recorded_before_restart"] == {f"/{ROBOT}/{t}": DEATH for t in ("cmd_vel", "state")}
    (fault,) = metrics["faults"]
    assert fault["died_at"] == pytest.approx((DEATH - 1) / RATE) and fault["back_at"] == pytest.approx(BACK / RATE)
    assert fault["missing_steps"] == BACK - DEATH and health["fault_steps"] == {ROBOT: BACK - DEATH}
    assert fault["died_at"] < fault["restarted_at"] < fault["back_at"]
    assert metrics["status"] == "recovered" and health["reasons"] == [] and exit_code("recovered") == 0
    assert status_lines("recovered", health)[0] == "status: recovered"


def test_messages_the_recorder_missed_after_a_restart_are_lost_not_hidden(tmp_path):
    """The successor sent 190 states, the bag holds 100 of the dead process and 190 - 30 of the
    successor's: 30 lost (the totals, 290 recorded against 190 sent, showed no loss)."""
    metrics = metrics_of(tmp_path, lost_after_restart=30)
    assert metrics["recording"]["lost"] == {f"/{ROBOT}/{t}": 30 for t in ("cmd_vel", "state")}
    assert metrics["status"] == "degraded"
    assert any(reason.startswith("lost: 60 message(s)") for reason in metrics["health"]["reasons"])
    (fault,) = metrics["faults"]
    assert fault["missing_steps"] == BACK - DEATH, "a loss after the restart is no part of the death's gap"


def series(t: np.ndarray, speed: np.ndarray, robot: str) -> AgentSeries:
    n = len(t)
    consensus = np.column_stack([np.zeros(n), speed])
    return AgentSeries(robot, t, np.zeros((n, 3)), np.zeros((n, 2)), consensus, np.ones(n, dtype=bool))


def synthetic_team(follower_t: np.ndarray, follower_speed: np.ndarray) -> TeamSeries:
    t = np.arange(100) / RATE
    leader = series(t, np.full(len(t), 0.2), "leader")
    tracking = LeaderTracking(
        t, np.zeros((len(t), 5)), np.zeros((len(t), 4)), np.zeros((len(t), 2)), np.zeros((len(t), 2)),
        np.zeros(len(t), dtype=bool), "convex",
    )  # fmt: skip
    return TeamSeries("leader", {"leader": leader, ROBOT: series(follower_t, follower_speed, ROBOT)}, tracking)


def test_four_samples_removed_are_four_missing_steps():
    t = np.arange(100) / RATE
    kept = np.r_[0:40, 44:100]
    team = synthetic_team(t[kept], np.full(len(kept), 0.2))
    (fault,) = fault_rejoins(team, [{"node": ROBOT, "died_at": 0.8}])
    assert fault["missing_steps"] == 4
    assert fault["died_at"] == pytest.approx(39 / RATE) and fault["back_at"] == pytest.approx(44 / RATE)


def test_a_follower_rejoins_after_its_last_bad_speed_error():
    """Speed error bad, good, bad, good after the death: rejoined at the first sample of the last
    good stretch, never at the first good one."""
    t = np.arange(100) / RATE
    speed = np.full(100, 0.2)
    speed[50:60] = 0.5  # bad
    speed[70:80] = 0.1  # bad again, after a good stretch
    team = synthetic_team(t, speed)
    (fault,) = fault_rejoins(team, [{"node": ROBOT, "died_at": 0.9}])
    assert fault["rejoined_at"] == pytest.approx(80 / RATE)
    speed[-1] = 0.5  # bad at the end: never rejoined
    (fault,) = fault_rejoins(synthetic_team(t, speed), [{"node": ROBOT, "died_at": 0.9}])
    assert fault["rejoined_at"] is None and fault["time_to_rejoin"] is None
