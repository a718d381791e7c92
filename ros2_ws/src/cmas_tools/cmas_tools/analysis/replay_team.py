"""The replay check of an agent whose decision depends on more than its odometry: a follower (in
either protocol, with or without the leader observer) and any agent that ran the safety filter.

Each agent is rebuilt from its recorded parameters (completed with the nodes' own defaults, from
their parameter tables) by the constructors the nodes call:
:meth:`cmas_follower.follower_core.FollowerCore.from_parameters` (Section 5's consensus, the
observer, the formation step) and :func:`cmas_common.safety_layer.safety_layer_from_parameters`;
each decision goes through :func:`cmas_common.decisions.sent_command` (saturate, then filter) as
in :class:`cmas_common.agent_node.AgentNode`; behind an impaired network, the follower's
:class:`cmas_common.impairments.Inbox`, built as the follower node builds it, is offered each
state as it arrived and gives the states due at each decision. Nothing of their mathematics is
redone here.

The inputs the bag does not pin down exactly are resolved by candidates
(:mod:`cmas_tools.analysis.replay_check` explains the neighbour states'): per channel — each
neighbour's ``state`` and, with the filter, the robot's ``surroundings`` — the newest message
sent before the command or one of the two before it, or the one the previous decision used,
newest first. In lockstep (``lockstep_source``) the report is no candidate: an agent with the
filter decides only once its step's report (stamped with the odometry's time) has come, so the
check takes that one. The combination kept is the first that reproduces exactly (else the first
within the tolerance, else the nearest: :func:`_resolve`) the recorded command, status and
published state (the consensus speed, and the leader estimate the agent shared: the observer's
state after the step, which pins it) and, in the paper protocol, the speed state v_i the next
driving decision publishes. Exact first: two inputs may give commands a few ulps apart, and only
the right one leaves the observer's state as the agent's. Each combination is tried on a copy of
the agent (its observer, speed state and deadlock breaker carry the choice forward); the one kept
goes on. A state difference (consensus speed, shared estimate) beyond the tolerance counts as a
difference, as a command's does; so does a stop where the run drove, or the reverse.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.agent_parameters import PARAMETERS as AGENT_PARAMETERS
from cmas_common.agent_parameters import SAFETY
from cmas_common.decisions import NO_ESTIMATE, AgentDecision, sent_command, shared_estimate
from cmas_common.impairments import Inbox, channels_from_parameters
from cmas_common.parameters import as_declared, flat_names
from cmas_common.safety_layer import SafetyLayer, safety_layer_from_parameters
from cmas_follower.follower_core import FollowerCore
from cmas_follower.follower_parameters import PARAMETERS as FOLLOWER_PARAMETERS
from cmas_tools.analysis.agent_frames import AgentFrame, decision_instants
from cmas_tools.analysis.replay_record import (
    Heard,
    Report,
    RobotCheck,
    Sent,
    TeamRecord,
    matched_commands,
    read_commands,
    read_poses,
)

CANDIDATES = 3  # the newest message sent before a command, and the two before it
_REPORT = "/surroundings"  # the channel of the filter's reports (no agent id has a slash)


class Law(Protocol):
    """What an agent decides with: :class:`LeaderLaw` or :class:`FollowerCore`."""

    def decide(self, t: float, pose: Sequence[float], heard: Mapping[Any, Sequence[float]]) -> AgentDecision: ...


class LeaderLaw:
    """The leader node's decision: its controller on the reference, from its odometry alone."""

    def __init__(self, controller, trajectory):
        self.controller, self.trajectory = controller, trajectory

    def decide(self, t: float, pose: Sequence[float], heard: Mapping[Any, Sequence[float]]) -> AgentDecision:
        out = self.controller.command(np.array(pose), self.trajectory.sample(t))
        return AgentDecision(out.v, out.omega, consensus_heading=pose[2], consensus_speed=out.v)


@dataclass(frozen=True)
class Outcome:
    """One recomputed decision: what the agent sent and published."""

    v: float
    omega: float
    status: str
    consensus_speed: float = math.nan
    estimate: tuple[float, ...] = NO_ESTIMATE
    speed_state: float = math.nan  # v_i after the step (the paper protocol)


@dataclass
class Replica:
    """An agent rebuilt from its parameters: its law, limits and safety filter, the last state it
    took from each source (``heard``) and, behind an impaired network, its inbound layer."""

    law: Law  # LeaderLaw or FollowerCore
    limits: ActuatorLimits
    safety: SafetyLayer | None
    leader: bool  # its shared estimate is its own pose and command
    inbox: Inbox | None = None
    heard: dict[str, Heard] = field(default_factory=dict)
    state_sources: list[str] = field(default_factory=list)  # the robots whose states its filter avoids

    def step(
        self,
        t: float,
        pose: tuple[float, float, float],
        arrived: dict[str, list[Heard]],
        report: Report | None,
        sensed: dict[str, list[tuple]],
    ) -> Outcome:
        """The agent node's ``_decide`` once the states ``arrived`` since the last decision (per
        source, in order) have come and, for the filter, with ``report`` the last it had and the
        other robots' states ``sensed`` since (``safety.state_sources``: (stamp, x, y, heading,
        healthy) each, the healthy ones heard); a stop sends zero and publishes no estimate. As the
        follower node: each state taken as it comes, or offered to the inbound layer and taken
        when due, in release order."""
        for robot, states in sensed.items():
            for stamp, x, y, heading, healthy in states:
                if healthy and self.safety is not None:
                    self.safety.hear(robot, stamp, x, y, heading)
        for source, states in arrived.items():
            for state in states:
                if self.inbox is None:
                    self.heard[source] = state
                else:
                    self.inbox.offer(source, state[0], state)
        if self.inbox is not None:
            self.heard.update(self.inbox.due(t))
        if report is not None and self.safety is not None:
            ids = report.ids if self.safety.bodies is not None else ()
            self.safety.sense(report.stamp, report.x, report.y, report.heading, report.age, ids)
        if isinstance(self.law, FollowerCore):
            self.law.switch(t)
        decision = self.law.decide(t, pose, self.heard)
        if not decision.ok:
            return Outcome(0.0, 0.0, decision.status)
        v, omega = sent_command(decision, t, pose, self.limits, self.safety)
        estimate = shared_estimate(decision, pose, v, omega, self.leader)
        speed = self.law.consensus.speed if isinstance(self.law, FollowerCore) else math.nan
        return Outcome(v, omega, "ok", float(decision.consensus_speed), estimate, speed)

    @property
    def sources(self) -> list[str]:
        """The agents whose states it hears (a follower's sources; none for the leader)."""
        return self.law.sources if isinstance(self.law, FollowerCore) else []

    @property
    def carries_speed(self) -> bool:
        """Whether the speed state v_i carries a choice forward (Section 5's protocol)."""
        return isinstance(self.law, FollowerCore) and self.law.protocol == "paper"


def full_parameters(recorded: dict, follower: bool) -> dict[str, Any]:
    """An agent's recorded parameters by their ROS names, completed with the defaults the node
    declares (its tables; None for one declared without a default, as
    :func:`cmas_common.declaration.declare` gives it) and typed as it declared them; the optional
    sections (``graph_schedule.*``, ``network.*``) as recorded."""
    tables = AGENT_PARAMETERS + SAFETY + (FOLLOWER_PARAMETERS if follower else ())
    return {spec.name: spec.default for spec in tables} | flat_names(as_declared(tables, recorded))


def replica(p: dict[str, Any], robot: str, leader_law: LeaderLaw | None = None) -> Replica:
    """The agent of parameters ``p`` (:func:`full_parameters`): the leader with ``leader_law``,
    else a follower (with the inbound layer of its ``network.*``, as the follower node builds it)."""
    limits = ActuatorLimits.from_parameters(p["v_max"], p["omega_max"])
    safety = safety_layer_from_parameters(p, limits, p["control_rate"], robot)
    avoided = [r for r in p["safety.state_sources"] or [] if r and r != robot] if safety is not None else []
    if leader_law is not None:
        return Replica(leader_law, limits, safety, leader=True, state_sources=avoided)
    core = FollowerCore.from_parameters(p, limits, p["control_rate"])
    network = {k.removeprefix("network."): v for k, v in p.items() if k.startswith("network.") and v is not None}
    inbox = None
    if network:
        seed, channels = channels_from_parameters(network)
        inbox = Inbox({s: channels[s] for s in core.sources}, seed, robot)
    return Replica(core, limits, safety, leader=False, inbox=inbox, state_sources=avoided)


def _options(send_times: np.ndarray, sent_ns: int, used: int) -> list[int | None]:
    """The candidate messages of one channel for a command sent at ``sent_ns``: c messages had (c
    = 0: none yet, else the newest is index c - 1): at most the number sent before the command,
    at least as many as the previous decision had, and as a last resort what the previous decision
    had (nothing new delivered yet: a subscription still matching at start-up misses several)."""
    newest = int(np.searchsorted(send_times, sent_ns, side="left"))
    lowest = min(newest, max(used, newest - CANDIDATES + 1))
    counts = list(range(newest, lowest - 1, -1)) + ([used] if used < lowest else [])
    return [c - 1 if c > 0 else None for c in counts]


def _state_differences(outcome: Outcome, sent: Sent) -> list[float]:
    """The differences of the published state (consensus speed, shared estimate), NaN against NaN
    counted as equal; infinite for a stop where the run drove or the reverse (or another stop)."""
    if outcome.status != sent.status:
        return [math.inf]
    if outcome.status != "ok":
        return []
    pairs = zip((outcome.consensus_speed, *outcome.estimate), (sent.consensus_speed, *sent.estimate))
    return [0.0 if math.isnan(a) and math.isnan(b) else abs(a - b) for a, b in pairs]


def _state_difference(outcome: Outcome, sent: Sent) -> float:
    """The largest of :func:`_state_differences` (0 for none)."""
    return max(_state_differences(outcome, sent), default=0.0)


@dataclass
class _Channels:
    """What one agent may have had of each channel — its sources' states, its surroundings'
    reports, the states of the robots its filter avoids (``sensed``, keyed ``/<robot>``) — the
    send times and messages, and per channel 1 + the index of the newest message used so far (0:
    none yet)."""

    sources: list[str]
    states: dict[str, tuple[np.ndarray, list[Heard]]]
    reports: list[Report] | None
    lockstep: bool
    sensed: dict[str, tuple[np.ndarray, list[tuple]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.used = {s: 0 for s in self.keys}
        if self.reports is not None:
            self.report_times = np.array([r.sent_ns for r in self.reports], dtype=np.int64)
            self.report_at = {round(r.stamp, 9): k for k, r in enumerate(self.reports)}

    @property
    def keys(self) -> list[str]:
        return self.sources + ([_REPORT] if self.reports is not None else []) + [f"/{r}" for r in self.sensed]

    def options(self, sent: Sent) -> dict[str, list[int | None]]:
        out = {s: _options(self.states[s][0], sent.sent_ns, self.used[s]) for s in self.sources}
        if self.reports is not None:
            exact = self.report_at.get(round(sent.t, 9)) if self.lockstep else None
            out[_REPORT] = (
                [exact] if exact is not None else _options(self.report_times, sent.sent_ns, self.used[_REPORT])
            )
        for robot, (times, _) in self.sensed.items():
            out[f"/{robot}"] = _options(times, sent.sent_ns, self.used[f"/{robot}"])
        return out

    def _since(self, key: str, messages: list, chosen: dict[str, int | None]) -> list:
        """The messages of channel ``key`` arrived since the last decision, up to the one chosen."""
        i = chosen[key]
        return messages[self.used[key] : 0 if i is None else i + 1]

    def inputs(self, chosen: dict[str, int | None]) -> tuple[dict[str, list[Heard]], Report | None, dict]:
        """The states arrived since the last decision per source (up to the one ``chosen``, the
        newest had), the report held, and the other robots' states arrived since."""
        arrived = {s: self._since(s, self.states[s][1], chosen) for s in self.sources}
        sensed = {r: self._since(f"/{r}", rows, chosen) for r, (_, rows) in self.sensed.items()}
        k = chosen.get(_REPORT)
        return arrived, None if k is None or self.reports is None else self.reports[k], sensed

    def take(self, chosen: dict[str, int | None]) -> None:
        for s, i in chosen.items():
            if i is not None:
                self.used[s] = max(self.used[s], i + 1)


def _distance(agent: Replica, outcome: Outcome, sent: Sent, next_speed: float | None) -> tuple[int, float]:
    """How far ``outcome`` is from the record — the command, the state published and, in the
    paper protocol, the speed state the next driving decision publishes — as (how many of those
    values differ at all, the largest difference): the nearest candidate is the one that
    reproduces the most values exactly (an altered command leaves its true inputs at one)."""
    differences = [abs(outcome.v - sent.v), abs(outcome.omega - sent.omega), *_state_differences(outcome, sent)]
    if next_speed is not None and agent.carries_speed and outcome.status == "ok":
        differences.append(abs(outcome.speed_state - next_speed))
    largest = max(differences)
    return sum(d != 0.0 for d in differences), largest if math.isfinite(largest) else math.inf


def _resolve(agent: Replica, channels: _Channels, sent: Sent, pose, next_speed: float | None, tolerance: float):
    """((the inputs chosen, the outcome, the agent after the step), whether they are not the
    newest): the first combination of candidates that reproduces the record exactly, else the
    first within ``tolerance``, else the nearest (:func:`_distance`; newest first among equals)."""
    options = channels.options(sent)
    combos = list(itertools.product(*(options[s] for s in channels.keys)))
    best, best_distance = None, (0, math.inf)
    for combo in combos:
        trial = copy.deepcopy(agent) if len(combos) > 1 else agent
        chosen = dict(zip(channels.keys, combo))
        outcome = trial.step(sent.t, pose, *channels.inputs(chosen))
        distance = _distance(agent, outcome, sent, next_speed)
        if distance[0] == 0:
            best = (chosen, outcome, trial)
            break
        if best is None or (best_distance[1] > tolerance and (distance[1] <= tolerance or distance < best_distance)):
            best, best_distance = (chosen, outcome, trial), distance
    assert best is not None  # itertools.product of non-empty option lists yields at least once
    return best, best[0] != {s: options[s][0] for s in channels.keys}


def check_agent(
    record: TeamRecord,
    robot: str,
    agent: Replica,
    sources: list[str],
    states: dict[str, tuple[np.ndarray, list[Heard]]],
    frame: AgentFrame,
    tolerance: float,
    lockstep: bool,
) -> RobotCheck:
    """Recompute ``robot``'s commands: ``sources`` the agents it hears, ``states`` {agent: (send
    times, [Heard])} of every agent; the filter's reports from ``record.reports``, the states of
    the robots it avoids from ``record``."""
    result = RobotCheck(robot)
    odometry = {round(o.t, 9): (o, pose) for o, pose in decision_instants(record.odometry[robot], frame)}
    result.decisions = len(odometry)
    sent_list = read_commands(record, robot, result)
    reports = record.reports.get(robot) if agent.safety is not None else None
    sensed = {r: read_poses(record, r) for r in agent.state_sources}
    channels = _Channels(sources, states, reports, lockstep, sensed)
    for k, sent, (_, pose) in matched_commands(sent_list, odometry, result, tolerance):
        if pose is None:  # non-finite odometry, refused by the agent node: a zero command, nothing decided
            result.add(sent.t, -sent.v, -sent.omega, tolerance)
            continue
        # v_i(t_k+1), the speed state this step makes: the next driving decision publishes it as
        # its consensus speed, unsaturated (the command may be clipped; stops publish 0)
        next_speed = next((n.consensus_speed for n in sent_list[k + 1 :] if n.status == "ok"), None)
        (chosen, outcome, agent), earlier = _resolve(agent, channels, sent, pose, next_speed, tolerance)
        result.resolved_earlier += int(earlier)
        channels.take(chosen)
        dstate = _state_difference(outcome, sent)
        result.add(sent.t, outcome.v - sent.v, outcome.omega - sent.omega, tolerance, dstate)
    return result
