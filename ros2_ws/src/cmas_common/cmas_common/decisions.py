"""What an agent decides each control step, and when it decides (ROS-free)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cmas_common.actuators import ActuatorLimits
    from cmas_common.safety_layer import SafetyLayer

#: (x, y, heading, v, omega) of an estimate nobody made
NO_ESTIMATE = (math.nan,) * 5


@dataclass(frozen=True)
class AgentDecision:
    """One control step of an agent: the command and what it tells its neighbours.

    ``v``, ``omega``: the body velocity command (m/s, rad/s), before actuator saturation.
    ``consensus_heading``, ``consensus_speed``: the agent's consensus states, published in its
    ``state`` for the followers that hear it.
    ``status``: ``"ok"``, or why the agent holds a zero command instead (e.g. a stale neighbour).
    ``leader_estimate``: (x, y, heading, v, omega) of the leader as the agent estimates it, shared
    in its ``state`` (None: it runs no observer); ``goal_distance``: m from its goal (a follower's
    place), the safety filter's deadlock breaker's progress measure (None: no goal).
    """

    v: float
    omega: float
    consensus_heading: float
    consensus_speed: float
    status: str = "ok"
    leader_estimate: tuple[float, float, float, float, float] | None = None
    goal_distance: float | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def decision_due(t: float, last_decision: float | None, control_rate: float) -> bool:
    """Whether an agent decides on a sample stamped ``t``: the first one, then one per control
    period (faster odometry is skipped, to a microsecond of slack for stamp rounding)."""
    return last_decision is None or t - last_decision >= 1.0 / control_rate - 1e-6


def decision_slot(t: float, control_rate: float) -> int:
    """The control period k of a sample stamped ``t`` (t in [k/rate, (k+1)/rate), to a microsecond
    of slack): an agent beside a robot outside cmas decides on the first sample of each slot, since
    wall-clock odometry jitters (one period after the last decision would skip some)."""
    return math.floor(t * control_rate + 1e-6)


def sent_command(
    decision: AgentDecision,
    t: float,
    pose: tuple[float, float, float],
    limits: ActuatorLimits,
    safety: SafetyLayer | None = None,
) -> tuple[float, float]:
    """The command an agent sends for an ok ``decision`` at ``t``: saturated to its ``limits``,
    then through its safety filter, the last step (the filter holds the limits itself)."""
    v, omega = limits.saturate(decision.v, decision.omega)
    if safety is not None:
        v, omega = safety.apply(t, pose, float(v), float(omega), decision.goal_distance)
    return float(v), float(omega)


def shared_estimate(
    decision: AgentDecision, pose: tuple[float, float, float], v: float, omega: float, leader: bool
) -> tuple[float, ...]:
    """The leader estimate an agent publishes with the command (v, omega) it sent for ``decision``:
    the leader's of itself is its pose and that command; a follower's its observer's
    (:data:`NO_ESTIMATE` without one)."""
    if leader:
        return (*pose, float(v), float(omega))
    return tuple(decision.leader_estimate or NO_ESTIMATE)
