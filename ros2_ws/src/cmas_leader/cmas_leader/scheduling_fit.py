"""Whether a gain file's scheduling box holds what a mission's reference needs (ROS-free).

The reference alone fixes two scheduling variables, omega_r and v_r (the others are tracking
errors, which depend on the robot). Outside the box the convex law clips zeta for its memberships
and the gains carry no guarantee, so a box that misses the reference's values means a run on
gains that were never designed for it. :func:`scheduling_misfits` samples the reference over
[0, duration] every ``SAMPLE_STEP_S`` (both ends included; at most ``MAX_SAMPLES`` samples),
finer than any control rate, and returns, for each of those variables in the box that a sample
leaves (by more than ``cmas_leader.qlpv.BOX_TOLERANCE``), the range the reference needs, the
box, and the fraction of the samples outside it. :func:`check_scheduling_fit` turns them into one
refusal, or into warnings when clipping is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmas_leader.qlpv import SchedulingSpace
from cmas_leader.trajectories import Trajectory

#: the scheduling variables the reference alone determines, with their units
REFERENCE_VARIABLES = {"omega_r": "rad/s", "v_r": "m/s"}
SAMPLE_STEP_S = 0.005
MAX_SAMPLES = 2_000_001

__all__ = [
    "MAX_SAMPLES",
    "REFERENCE_VARIABLES",
    "SAMPLE_STEP_S",
    "Misfit",
    "SchedulingFitError",
    "check_scheduling_fit",
    "mission_span",
    "scheduling_misfits",
]


class SchedulingFitError(ValueError):
    """The gain file's scheduling box does not hold what the reference needs."""


@dataclass(frozen=True)
class Misfit:
    """One reference variable that leaves the gain file's box during the mission."""

    variable: str
    needed: tuple[float, float]  # the reference's [min, max] over the mission
    covered: tuple[float, float]  # the gain file's box
    fraction_outside: float  # of the mission's samples, in (0, 1]

    def describe(self) -> str:
        """``scheduling variable v_r: the reference needs [0.2, 0.2] m/s, the gains cover [0.3, 0.5] (clipped all run)``."""
        unit = REFERENCE_VARIABLES[self.variable]
        if self.fraction_outside >= 1.0:
            when = "clipped all run"
        else:
            when = f"clipped {100.0 * self.fraction_outside:.3g} % of the run"
        return (
            f"scheduling variable {self.variable}: the reference needs [{self.needed[0]:.4g}, {self.needed[1]:.4g}] "
            f"{unit}, the gains cover [{self.covered[0]:.4g}, {self.covered[1]:.4g}] ({when})"
        )


def mission_span(trajectory: Trajectory, duration: float | None = None) -> float:
    """``duration`` if given (finite, > 0), else the reference's own span: one period of a closed
    curve, the length in time of an open path."""
    if duration is not None:
        if isinstance(duration, bool) or not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration: expected a positive number of seconds, got {duration!r}")
        return float(duration)
    span = trajectory.period if trajectory.period is not None else trajectory.duration
    if not math.isfinite(span):
        raise ValueError("duration: the reference has no period or end; give the mission's duration")
    return float(span)


def scheduling_misfits(space: SchedulingSpace, trajectory: Trajectory, duration: float | None = None) -> list[Misfit]:
    """The reference variables of ``space`` that the reference takes outside its box over
    [0, :func:`mission_span`], in the order of ``space``; empty when the box holds them."""
    span = mission_span(trajectory, duration)
    n = min(MAX_SAMPLES, math.ceil(span / SAMPLE_STEP_S) + 1)
    series = trajectory.sample_many(np.linspace(0.0, span, n))
    values = {"omega_r": series.omega, "v_r": series.v}
    misfits = []
    for j, name in enumerate(space.names):
        if name not in values:
            continue
        column = np.zeros((n, space.p))
        column[:, j] = values[name]
        outside = space.outside(column)[:, j]
        if outside.any():
            lower, upper = space.bounds[j]
            misfits.append(
                Misfit(
                    name,
                    (float(values[name].min()), float(values[name].max())),
                    (float(lower), float(upper)),
                    float(outside.mean()),
                )
            )
    return misfits


def check_scheduling_fit(
    space: SchedulingSpace,
    trajectory: Trajectory,
    duration: float | None,
    source: str,
    allow_clipping: bool = False,
) -> list[str]:
    """Refuse (:class:`SchedulingFitError`, one line naming ``source``, each variable, the box and
    the values) gains whose box misses the reference; with ``allow_clipping``, the same facts as
    warnings. Returns the warnings (empty when the box holds the reference)."""
    misfits = scheduling_misfits(space, trajectory, duration)
    if not misfits:
        return []
    facts = "; ".join(m.describe() for m in misfits)
    if not allow_clipping:
        raise SchedulingFitError(
            f"gain file {source}: {facts}; pass --allow-clipping (leader parameter allow_clipping) to run anyway"
        )
    return [f"gain file {source}: running with zeta clipped: {facts}"]
