"""What the replay check (:mod:`cmas_tools.analysis.replay_check`) reads of a bag, and what it
reports of one robot.

One pass over the bag reads every agent's odometry (as the agent read it:
:mod:`cmas_tools.analysis.agent_frames`), its commands, its states (each with the leader
estimate it shared) and, for an agent that ran the safety filter beside the simulator, the
reports of its surroundings (``/<robot>/surroundings``, cmas_msgs/Surroundings), each with its
send time: the check pairs a command with the inputs sent before it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cmas_common.command_types import command_velocity
from cmas_common.conversions import seconds_after
from cmas_tools.analysis.agent_frames import AgentFrame, Odom, team_topics
from cmas_tools.analysis.run_metrics import WATCHDOG_STATUS
from cmas_tools.bag.reader import Bag, BagError, read_messages

#: (stamp, consensus heading, consensus speed, leader x, y, heading, v, omega): what a follower
#: takes of a state it hears (:data:`cmas_common.cdr.StateHeard`)
Heard = tuple[float, float, float, float, float, float, float, float]


@dataclass
class RobotCheck:
    """The comparison of one robot's recomputed commands with the recorded ones."""

    robot: str
    decisions: int = 0
    compared: int = 0
    max_dv: float = 0.0
    max_domega: float = 0.0
    max_dstate: float = 0.0  # the published state besides the command: consensus speed, leader estimate
    sum_dv2: float = 0.0
    sum_domega2: float = 0.0
    first_difference: float | None = None  # simulated time of the first command beyond tolerance
    resolved_earlier: int = 0
    skipped: int = 0  # the odometry watchdog's stops: they answer no odometry, so nothing to recompute
    unexplained: int = 0  # recorded commands with no odometry of their instant in the bag (counted as differing)
    notes: list[str] = field(default_factory=list)
    not_checked: str = ""  # why this robot's commands are not recomputed (its law is not one the check replays)

    def add(self, t: float, dv: float, domega: float, tolerance: float, dstate: float = 0.0) -> None:
        self.compared += 1
        dv, domega, dstate = abs(dv), abs(domega), abs(dstate)
        if not (math.isfinite(dv) and math.isfinite(domega)):
            dv = domega = math.inf
        if not math.isfinite(dstate):
            dstate = math.inf
        self.max_dv, self.max_domega = max(self.max_dv, dv), max(self.max_domega, domega)
        self.max_dstate = max(self.max_dstate, dstate)
        self.sum_dv2 += dv * dv
        self.sum_domega2 += domega * domega
        if self.first_difference is None and max(dv, domega, dstate) > tolerance:
            self.first_difference = t

    @property
    def rms_dv(self) -> float:
        return math.sqrt(self.sum_dv2 / self.compared) if self.compared else 0.0

    @property
    def rms_domega(self) -> float:
        return math.sqrt(self.sum_domega2 / self.compared) if self.compared else 0.0

    def passed(self, tolerance: float) -> bool:
        return self.compared > 0 and max(self.max_dv, self.max_domega, self.max_dstate) <= tolerance

    def as_dict(self) -> dict:
        return {
            "robot": self.robot,
            "decisions": self.decisions,
            "compared": self.compared,
            "max_abs_dv": self.max_dv,
            "rms_dv": self.rms_dv,
            "max_abs_domega": self.max_domega,
            "rms_domega": self.rms_domega,
            "max_abs_dstate": self.max_dstate,
            "first_difference_t": self.first_difference,
            "resolved_earlier": self.resolved_earlier,
            "skipped": self.skipped,
            "unexplained": self.unexplained,
            "notes": list(self.notes),
            "not_checked": self.not_checked or None,
        }


@dataclass(frozen=True)
class Sent:
    """A recorded command with the agent state published right after it."""

    sent_ns: int  # the cmd_vel's send time
    v: float
    omega: float
    t: float  # the state's stamp: the decision's instant
    status: str
    consensus_heading: float
    consensus_speed: float
    estimate: tuple[float, float, float, float, float]  # the leader estimate it shared (NaN: none)


@dataclass(frozen=True)
class Report:
    """A recorded report of a robot's surroundings, as its agent took it."""

    sent_ns: int
    stamp: float  # mission time, as the agent computed it
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    age: np.ndarray
    ids: tuple[str, ...]


@dataclass
class TeamRecord:
    """What the check reads of every agent's odometry, commands, states and surroundings, from one
    pass over the bag (a pass a topic was one over every chunk, each holding every topic: O(N^2))."""

    where: str
    odometry: dict[str, list[Odom]]
    commands: dict[str, list[tuple[int, float, float]]]  # send time [ns], v, omega
    states: dict[str, list[tuple]]  # send time [ns], stamp, status, consensus heading, speed, estimate (5), pose
    reports: dict[str, list[Report]] = field(default_factory=dict)  # the agents whose surroundings are read


def _stamp(msg) -> float:
    return seconds_after(msg.header.stamp.sec, msg.header.stamp.nanosec, 0)


def read_team(bag: Bag, frames: dict[str, AgentFrame], surroundings: dict[str, str] | None = None) -> TeamRecord:
    """Every agent's odometry, commands and states; ``surroundings``: robot -> its surroundings
    topic, read for the agents named."""
    agents = list(frames)
    record = TeamRecord(
        str(bag.folder or bag.path), {a: [] for a in agents}, {a: [] for a in agents}, {a: [] for a in agents}
    )
    topics = team_topics(frames)
    for robot, topic in (surroundings or {}).items():
        topics[topic] = (robot, "surroundings")
        record.reports[robot] = []
    for m in read_messages(bag, topics):
        robot, kind = topics[m.topic]
        s = m.message
        if kind == "odom":
            record.odometry[robot].append(frames[robot].odometry(s))
        elif kind == "cmd_vel":
            record.commands[robot].append((m.publish_time_ns, *command_velocity(s)))  # Twist or TwistStamped
        elif kind == "surroundings":
            stamp = seconds_after(s.header.stamp.sec, s.header.stamp.nanosec, frames[robot].start_ns)
            x, y, heading, age = (np.asarray(values, dtype=float) for values in (s.x, s.y, s.heading, s.age))
            record.reports[robot].append(Report(m.publish_time_ns, stamp, x, y, heading, age, tuple(s.agent_id)))
        else:
            estimate = (s.leader_x, s.leader_y, s.leader_heading, s.leader_speed, s.leader_turn_rate)
            pose = (s.x, s.y, s.heading, s.healthy)
            record.states[robot].append(
                (m.publish_time_ns, _stamp(s), s.status, s.consensus_heading, s.consensus_speed, estimate, pose)
            )
    for reports in record.reports.values():
        reports.sort(key=lambda r: r.sent_ns)
    return record


def read_commands(record: TeamRecord, robot: str, result: RobotCheck) -> list[Sent]:
    """The robot's cmd_vel in send order, each paired with the state it published after it; zero
    commands after the last state (the mission's end, or a team stop's: no decision made them) are
    noted in ``result``, not paired."""
    cmds = sorted(record.commands[robot], key=lambda c: c[0])
    states = sorted(record.states[robot], key=lambda s: s[0])
    ending = cmds[len(states) :]
    if ending and states and ending[0][0] > states[-1][0] and all(c[1:] == (0.0, 0.0) for c in ending):
        cmds = cmds[: len(states)]
        zeros = f"{len(ending)} zero command" + ("s" if len(ending) != 1 else "")
        result.notes.append(f"{zeros} after the last decision (the mission's end or a team stop) not recomputed")
    if len(cmds) != len(states):
        raise BagError(
            f"bag {record.where}: /{robot}/cmd_vel has {len(cmds)} messages but /{robot}/state "
            f"{len(states)}: every decision publishes one of each"
        )
    return [Sent(c[0], c[1], c[2], *s[1:6]) for c, s in zip(cmds, states)]


def read_states(record: TeamRecord, robot: str) -> tuple[np.ndarray, list[Heard]]:
    """(send times (n,), [:data:`Heard`]) of ``/<robot>/state``: what a follower takes of each."""
    rows = sorted(record.states[robot], key=lambda r: r[0])
    return np.array([r[0] for r in rows], dtype=np.int64), [(r[1], r[3], r[4], *r[5]) for r in rows]


def read_poses(record: TeamRecord, robot: str) -> tuple[np.ndarray, list[tuple]]:
    """(send times (n,), [(stamp, x, y, heading, healthy)]) of ``/<robot>/state``: what another
    robot's safety filter takes of each (``safety.state_sources``)."""
    rows = sorted(record.states[robot], key=lambda r: r[0])
    return np.array([r[0] for r in rows], dtype=np.int64), [(r[1], *r[6]) for r in rows]


def matched_commands(sent_list: list[Sent], by_stamp: dict, result: RobotCheck, tolerance: float):
    """Each recorded command to explain, as (its index, it, the entry of ``by_stamp`` at its stamp).
    Watchdog stops are counted as skipped; a command with no entry as unexplained (an infinite
    difference): neither is yielded."""
    for k, sent in enumerate(sent_list):
        if sent.status == WATCHDOG_STATUS:
            result.skipped += 1
            continue
        found = by_stamp.get(round(sent.t, 9))
        if found is None:
            result.unexplained += 1
            result.add(sent.t, math.inf, math.inf, tolerance)
            continue
        yield k, sent, found
