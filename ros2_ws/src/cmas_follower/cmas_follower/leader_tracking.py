"""A follower's use of the leader observer, in either protocol (ROS-free).

What a follower hears of a source is :data:`cmas_common.cdr.StateHeard`: (stamp, consensus
heading, consensus speed, and the source's leader estimate x, y, heading, v, omega); the leader's
estimate is its own state. :class:`LeaderTracking` feeds those estimates to the follower's
:class:`~cmas_follower.leader_observer.LeaderObserver` each step and, for ``protocol:
formation``, drives to the follower's place with a
:class:`~cmas_follower.formation.FormationTracker` (:meth:`LeaderTracking.formation_step`); for
the paper protocol it gives the estimated turn rate that the consensus step feeds forward
(:meth:`LeaderTracking.estimate`).

A follower never drives on news older than ``timeout``: while none of its sources has been fresh
for that long, the formation step stops the robot with a "stale neighbour" status naming the
source heard last, and the paper protocol's own check stops it.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass

from cmas_follower.consensus import STALE_PREFIX
from cmas_follower.formation import FormationTracker
from cmas_follower.leader_observer import LeaderEstimate, LeaderObserver

__all__ = ["FormationStep", "LeaderTracking", "WAITING_FOR_ESTIMATE"]

AgentId = Hashable

#: The status of a follower that has no estimate of the leader yet.
WAITING_FOR_ESTIMATE = "waiting for a leader estimate"


@dataclass(frozen=True)
class FormationStep:
    """One formation step: the command (within the limits), ``status`` ("ok" or why the robot
    stops), the estimate used (None if none) and the distance to the place (m, NaN without)."""

    v: float
    omega: float
    status: str
    estimate: LeaderEstimate | None
    distance: float = math.nan


class LeaderTracking:
    """One follower's observer of the leader, and its place if it is in a formation."""

    def __init__(self, observer: LeaderObserver, leader_id: AgentId, tracker: FormationTracker | None = None):
        self.observer = observer
        self.leader_id = leader_id
        self.tracker = tracker

    def estimate(self, t: float, heard: Mapping[AgentId, Sequence[float]]) -> LeaderEstimate | None:
        """The observer's estimate at ``t`` from the last state heard from each source."""
        estimates = {source: _estimate_of(values) for source, values in heard.items()}
        leader = estimates.pop(self.leader_id, None)
        return self.observer.update(t, estimates, leader)

    def stale_source(self, t: float, heard: Mapping[AgentId, Sequence[float]]) -> str | None:
        """The status of a follower none of whose sources is fresh (None while one is)."""
        sources = [*self.observer.neighbour_weights, *([self.leader_id] if self.observer.leader_weight > 0 else [])]
        stamps = {s: heard[s][0] for s in sources if s in heard}
        if not stamps:
            return None
        newest = max(stamps, key=lambda s: stamps[s])
        age = t - stamps[newest]
        return None if age <= self.observer.timeout else f"{STALE_PREFIX}{newest} ({age:.2f} s old)"

    def formation_step(
        self, t: float, pose: Sequence[float], heard: Mapping[AgentId, Sequence[float]]
    ) -> FormationStep:
        """The formation protocol's step at ``t`` for the follower at ``pose`` = (x, y, heading)."""
        assert self.tracker is not None, "formation_step needs a place (a FormationTracker)"
        estimate = self.estimate(t, heard)
        stale = self.stale_source(t, heard)
        if stale is not None:
            return FormationStep(0.0, 0.0, stale, estimate)
        if estimate is None:
            return FormationStep(0.0, 0.0, WAITING_FOR_ESTIMATE, None)
        command = self.tracker.command(pose, estimate)
        return FormationStep(command.v, command.omega, "ok", estimate, command.distance)


def _estimate_of(values: Sequence[float]) -> LeaderEstimate:
    """The leader estimate a source shares, from :data:`cmas_common.cdr.StateHeard`."""
    stamp, _, _, x, y, heading, v, omega = values
    return LeaderEstimate(x, y, heading, v, omega, stamp)
