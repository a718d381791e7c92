"""A follower's decision from what it has heard, in either protocol (ROS-free).

:class:`FollowerCore` is what :class:`cmas_follower.follower_node.FollowerNode` decides with, and
what the replay check (:mod:`cmas_tools.analysis.replay_team`) rebuilds from a recorded run's
parameters: Section 5's consensus (:func:`cmas_follower.consensus.follower_decision`), with the
leader observer's turn rate fed forward when ``observer`` is on, or the formation step
(:meth:`cmas_follower.leader_tracking.LeaderTracking.formation_step`) for ``protocol:
formation``, on the graph in force (a switching graph's, ``graph_schedule.*``: :meth:`FollowerCore.switch`
reweights the consensus at the first decision in a new graph, the speed state v_i kept).
``heard`` maps each source to the last :data:`cmas_common.cdr.StateHeard` taken from it; the node
owns how states arrive (its network layer).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from cmas_common.actuators import ActuatorLimits
from cmas_common.decisions import AgentDecision
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_follower.formation import FormationTracker
from cmas_follower.leader_observer import LeaderObserver
from cmas_follower.leader_tracking import LeaderTracking
from cmas_follower.topology import FollowerSchedule

__all__ = ["PROTOCOLS", "FollowerCore"]

#: The follower protocols (the ``protocol`` parameter).
PROTOCOLS = ("paper", "formation")


@dataclass
class FollowerCore:
    """One follower's consensus, its observer and place (``tracking``, None for the paper
    protocol without an observer), and how it decides."""

    consensus: FollowerConsensus
    tracking: LeaderTracking | None
    leader_id: str
    neighbour_timeout: float
    period: float  # s, one control period
    protocol: str = "paper"
    schedule: FollowerSchedule | None = None  # a switching graph
    graph_index: int = 0  # the schedule's graph in force at the last decision

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any], limits: ActuatorLimits, control_rate: float) -> FollowerCore:
        """The core of the follower node's parameters ``p``: every one of
        :data:`cmas_follower.follower_parameters.PARAMETERS` by name and, for a switching graph,
        those of ``SCHEDULE`` (``graph_schedule.*``, None or absent without one)."""
        names = [n for n in p["neighbours"] if n]
        weights = list(p["neighbour_weights"])[: len(names)]
        if len(weights) != len(names):
            raise ValueError(f"neighbour_weights: expected one weight per neighbour {names}, got {weights}")
        given = {k.removeprefix("graph_schedule."): v for k, v in p.items() if k.startswith("graph_schedule.")}
        given = {k: v for k, v in given.items() if v is not None}
        schedule = (
            FollowerSchedule.from_parameters(given, dict(zip(names, weights)), p["leader_weight"], p["leader_id"])
            if given
            else None
        )
        if p["protocol"] not in PROTOCOLS:
            raise ValueError(f"protocol: expected paper or formation, got {p['protocol']!r}")
        consensus = FollowerConsensus(
            dict(zip(names, weights)), p["leader_weight"], p["initial_speed"], allow_isolated=schedule is not None
        )
        tracking = None
        if p["protocol"] == "formation" or p["observer"]:
            if schedule is not None:
                raise ValueError("observer: the leader observer runs on a fixed graph (no graph_schedule)")
            observer = LeaderObserver(
                dict(zip(names, weights)), p["leader_weight"], p["observer_gain"], p["neighbour_timeout"]
            )
            tracker = None
            if p["protocol"] == "formation":
                place, gains = list(p["place"]), list(p["formation_gains"])
                if len(place) != 2 or len(gains) != 3:
                    raise ValueError(f"place, formation_gains: expected 2 and 3 numbers, got {place} and {gains}")
                tracker = FormationTracker(place, limits, *gains)
            tracking = LeaderTracking(observer, p["leader_id"], tracker)
        period = 1.0 / control_rate
        return cls(consensus, tracking, p["leader_id"], p["neighbour_timeout"], period, p["protocol"], schedule)

    @property
    def sources(self) -> list[str]:
        """Every source it hears: the neighbours, then the leader if heard (a switching graph's:
        those of every graph, in order of first appearance)."""
        if self.schedule is not None:
            return list(self.schedule.sources)
        names = [str(n) for n in self.consensus.neighbour_weights]
        return names + ([self.leader_id] if self.consensus.hears_leader else [])

    def switch(self, t: float) -> int | None:
        """Apply the switching graph's graph in force at ``t``: its index if that is another graph
        than the last decision's (the consensus reweighted, v_i kept), else None."""
        if self.schedule is None:
            return None
        k = self.schedule.index(t)
        if k == self.graph_index:
            return None
        self.consensus.reweight(*self.schedule.weights(k))
        self.graph_index = k
        return k

    def decide(self, t: float, pose: Sequence[float], heard: Mapping[Hashable, Sequence[float]]) -> AgentDecision:
        """The decision at ``t`` for the robot at ``pose`` = (x, y, unwrapped heading)."""
        if self.protocol == "formation":
            return self._formation(t, pose, heard)
        return self._consensus(t, pose, heard)

    def _consensus(self, t: float, pose: Sequence[float], heard) -> AgentDecision:
        """Section 5's step; with the observer, its turn-rate estimate fed forward."""
        estimate = self.tracking.estimate(t, heard) if self.tracking is not None else None
        v, omega, status = follower_decision(
            self.consensus,
            heard,
            self.leader_id,
            t,
            pose[2],
            self.neighbour_timeout,
            self.period,
            None if estimate is None else estimate.omega,
        )
        shared = None if estimate is None else tuple(estimate.as_array().tolist())
        return AgentDecision(v, omega, pose[2], v, status, leader_estimate=shared)

    def _formation(self, t: float, pose: Sequence[float], heard) -> AgentDecision:
        """The formation protocol's step: to the place, from the observer's estimate."""
        assert self.tracking is not None
        step = self.tracking.formation_step(t, pose, heard)
        shared = None if step.estimate is None else tuple(step.estimate.as_array().tolist())
        return AgentDecision(
            step.v, step.omega, pose[2], step.v, step.status, leader_estimate=shared, goal_distance=step.distance
        )
