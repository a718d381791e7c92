"""Tuning the Kanayama baseline on a mission at a given peak-input budget (ROS-free).

A comparison whose baseline is untuned, or whose controllers spend different effort, says
nothing; so the baseline is tuned the same way every time, by this procedure:

1. **Mission.** The leader alone on the scenario (:class:`Mission`: reference, start pose,
   duration, control and physics rates, actuator limits), simulated by
   :func:`cmas_tools.analysis.offline.simulate_tracking`, the simulation the ROS runs reproduce
   bit for bit.
2. **Objective.** The time RMS over the mission of the world-frame position error norm,
   sqrt(RMS x^2 + RMS y^2) (:func:`evaluate`).
3. **Budget.** The peak |v| and peak |omega| of the command *sent* (after the actuator limits,
   if any) must not exceed the budget: the peaks of the design the baseline is compared with.
4. **Search.** A log-spaced grid over (kx, ky, ktheta) (:data:`GRID`: 6 x 5 x 5 points), then a
   compass (pattern) search in log-gain space from the best grid point within the budget: each
   gain multiplied and divided by a factor (first 2), a move kept when it lowers the RMS and
   stays within the budget, the factor square-rooted when no move helps, until it is below
   1.02 or the evaluations run out. The answer is the best point evaluated within the budget.

:func:`tune_kanayama` returns every evaluated point with its figures, so the result can be
printed and re-checked. ``benchmarks/tune_kanayama.py`` runs it on the shipped scenarios.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_leader.kanayama import KanayamaController
from cmas_leader.tracking import TrackingController
from cmas_tools.analysis.metrics import control_energy, settling_time, tracking_rms
from cmas_tools.analysis.offline import simulate_tracking

__all__ = [
    "GRID",
    "Budget",
    "Evaluation",
    "Mission",
    "TuningResult",
    "evaluate",
    "tune_kanayama",
]

#: the search grid of step 4: kx (1/s), ky (1/m^2), ktheta (1/m)
GRID = (
    tuple(np.geomspace(0.25, 8.0, 6).tolist()),
    tuple(np.geomspace(4.0, 1024.0, 5).tolist()),
    tuple(np.geomspace(2.0, 64.0, 5).tolist()),
)


@dataclass(frozen=True)
class Mission:
    """The leader's mission alone: what :func:`simulate_tracking` needs."""

    name: str
    reference: object  # a trajectory with sample(t)
    pose0: tuple[float, float, float]
    duration: float
    control_rate: float = 50.0
    physics_rate: float = 200.0
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)

    @classmethod
    def from_scenario(cls, scenario, *, pose0=None, limits: ActuatorLimits | None = None, name: str | None = None):
        """The scenario's leader mission; ``pose0`` and ``limits`` (default: the scenario's) replace
        its start and actuator limits."""
        return cls(
            name or scenario.name,
            scenario.trajectory(),
            _pose(pose0 if pose0 is not None else scenario.leader.pose),
            float(scenario.duration),
            float(scenario.control_rate),
            float(scenario.physics_rate),
            limits if limits is not None else ActuatorLimits(scenario.v_max, scenario.omega_max),
        )


@dataclass(frozen=True)
class Evaluation:
    """One controller on one mission: the figures of the front and of the tuning."""

    rms: float  # m, time RMS of the position error norm over the mission
    rms_x: float
    rms_y: float
    rms_second_half: float  # m, the same over the second half of the mission
    peak_v: float  # m/s, of the command sent
    peak_omega: float  # rad/s, of the command sent
    peak_v_raw: float  # m/s, as the law computed it (before the limits)
    peak_omega_raw: float
    energy: float  # integral of v^2 + omega^2 of the command sent (ZOH)
    settling_time: float | None  # s after which the position error stays < 5 cm (None: never)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def evaluate(controller: TrackingController, mission: Mission) -> Evaluation:
    """Simulate ``controller`` on ``mission`` and take its figures."""
    run = simulate_tracking(
        controller,
        mission.reference,
        mission.pose0,
        mission.duration,
        control_rate=mission.control_rate,
        physics_rate=mission.physics_rate,
        limits=mission.limits,
    )
    whole = tracking_rms(run.t, run.pose, run.reference)
    half = 0.5 * (run.t[0] + run.t[-1])
    late = tracking_rms(run.t, run.pose, run.reference, t_start=half)
    settle = settling_time(run.t, run.world_error, 0.05)
    return Evaluation(
        rms=float(np.hypot(*whole)),
        rms_x=float(whole[0]),
        rms_y=float(whole[1]),
        rms_second_half=float(np.hypot(*late)),
        peak_v=float(np.abs(run.command[:, 0]).max()),
        peak_omega=float(np.abs(run.command[:, 1]).max()),
        peak_v_raw=float(np.abs(run.command_raw[:, 0]).max()),
        peak_omega_raw=float(np.abs(run.command_raw[:, 1]).max()),
        energy=control_energy(run.t, run.command[:, 0], run.command[:, 1]),
        settling_time=None if math.isinf(settle) else float(settle),
    )


@dataclass(frozen=True)
class Budget:
    """Peak |v| <= v (m/s) and peak |omega| <= omega (rad/s) of the command sent."""

    v: float
    omega: float

    def excess(self, e: Evaluation) -> float:
        """The largest relative excess over the budget (0 within it)."""
        return max(0.0, e.peak_v / self.v - 1.0, e.peak_omega / self.omega - 1.0)

    @classmethod
    def of(cls, e: Evaluation, slack: float = 1e-9) -> Budget:
        """The peaks of an evaluated design, as a budget (``slack`` for rounding)."""
        return cls(e.peak_v * (1.0 + slack), e.peak_omega * (1.0 + slack))


@dataclass(frozen=True)
class TuningResult:
    gains: dict[str, float]  # kx, ky, ktheta
    evaluation: Evaluation
    budget: Budget
    mission: str
    points: tuple[tuple[dict[str, float], Evaluation], ...]  # every point evaluated, in order

    @property
    def n_evaluations(self) -> int:
        return len(self.points)


def _pose(values) -> tuple[float, float, float]:
    x, y, phi = (float(v) for v in values)
    return (x, y, phi)


def _gains(log_k: Sequence[float] | np.ndarray) -> dict[str, float]:
    return dict(zip(("kx", "ky", "ktheta"), (float(math.exp(v)) for v in log_k)))


def tune_kanayama(
    mission: Mission,
    budget: Budget,
    *,
    grid: tuple[Sequence[float], Sequence[float], Sequence[float]] = GRID,
    refine_evaluations: int = 60,
    progress: Callable[[str], None] | None = None,
) -> TuningResult:
    """Kanayama's (kx, ky, ktheta) of least position RMS on ``mission`` within ``budget``, by the
    procedure of this module (grid, then compass search). ``refine_evaluations`` = 0 skips the
    refinement. Raises ``ValueError`` when no grid point is within the budget."""
    points: list[tuple[dict[str, float], Evaluation]] = []
    cache: dict[tuple[float, ...], Evaluation] = {}

    def run(gains: dict[str, float]) -> Evaluation:
        key = tuple(round(gains[k], 12) for k in ("kx", "ky", "ktheta"))
        if key not in cache:
            cache[key] = evaluate(KanayamaController(**gains), mission)
            points.append((gains, cache[key]))
        return cache[key]

    for kx in grid[0]:
        for ky in grid[1]:
            for kt in grid[2]:
                run({"kx": float(kx), "ky": float(ky), "ktheta": float(kt)})
    if progress:
        progress(f"tune: {mission.name}: {len(points)} grid points evaluated")
    within = [(g, e) for g, e in points if budget.excess(e) == 0.0]
    if not within:
        raise ValueError(f"no grid point of Kanayama's gains is within the budget {budget} on {mission.name}")
    best_gains, _ = min(within, key=lambda p: p[1].rms)
    if refine_evaluations > 0:
        n_before = len(points)
        log_k = np.log([best_gains["kx"], best_gains["ky"], best_gains["ktheta"]])
        best = run(best_gains).rms
        step = math.log(2.0)
        while step > math.log(1.02) and len(points) - n_before < refine_evaluations:
            moved = False
            for axis in range(3):
                for sign in (1.0, -1.0):
                    if len(points) - n_before >= refine_evaluations:
                        break
                    trial = log_k.copy()
                    trial[axis] += sign * step
                    e = run(_gains(trial))
                    if budget.excess(e) == 0.0 and e.rms < best:
                        log_k, best, moved = trial, e.rms, True
            if not moved:
                step *= 0.5
        if progress:
            progress(f"tune: {mission.name}: {len(points) - n_before} refinement points evaluated")
    within = [(g, e) for g, e in points if budget.excess(e) == 0.0]
    gains, evaluation = min(within, key=lambda p: p[1].rms)
    return TuningResult(gains, evaluation, budget, mission.name, tuple(points))
