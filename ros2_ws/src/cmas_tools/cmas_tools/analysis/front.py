"""The RMS-effort front of a scenario: every controller family's designs, side by side (ROS-free).

For a scenario's leader mission (offline, :mod:`cmas_tools.analysis.tuning`'s :func:`evaluate`,
the simulation the ROS runs reproduce bit for bit), each design of each family is run without
and with actuator limits, and its time RMS of the position error set against three measures of
effort: peak |v|, peak |omega| (of the command sent) and the control energy, the integral of
v^2 + omega^2. A design is *non-dominated* when no other design of the same mission has an RMS
and all three efforts at most its own, one of them lower. For each effort measure alone, the
two-dimensional front (the least RMS for each effort budget) says which family is best where
(:func:`describe`); :func:`equal_budget_table` gives each family's best design within given peak
budgets, the equal-effort comparison. ``cmas compare --front`` draws it
(:func:`cmas_tools.analysis.compare_figures.front_figure`: the figures go through the report's
plotting, which is not ROS-free).

Families (:func:`default_designs`): Kanayama on a 3 x 3 x 3 log grid of (kx, ky, ktheta), its
default (1, 25, 10) and the scenario's own (tuned) gains; the convex law with the bounded family
(``gains/bounded.json``, ``gains/bounded-scale-*.json``), with the repaired family
(``gains/repaired.json``, ``gains/repaired-effort-energy-*.json``) and with the paper's Appendix
gains (uncertified).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.resources import share_path
from cmas_leader.controllers import make_controller
from cmas_leader.tracking import TrackingController
from cmas_tools.analysis.tuning import Evaluation, Mission, evaluate

__all__ = [
    "BURGER",
    "EFFORTS",
    "Design",
    "FrontPoint",
    "default_designs",
    "describe",
    "equal_budget_table",
    "non_dominated",
    "run_front",
    "two_d_front",
]

BURGER = ActuatorLimits(0.22, 2.84)  # TurtleBot3 Burger
#: effort measure -> (label, unit)
EFFORTS = {"peak_v": ("peak |v|", "m/s"), "peak_omega": ("peak |ω|", "rad/s"), "energy": ("energy ∫v²+ω² dt", "")}
KANAYAMA_GRID = ((0.5, 2.0, 8.0), (4.0, 64.0, 1024.0), (2.0, 11.3, 64.0))
COLORS = {
    "kanayama": "tab:blue",
    "convex bounded": "tab:red",
    "convex repaired": "tab:green",
    "convex appendix (uncertified)": "tab:purple",
}


@dataclass(frozen=True)
class Design:
    """One controller of a family: the convex law with a gain file, or Kanayama with gains."""

    family: str
    name: str
    gains_file: str | None = None
    kanayama: tuple[float, float, float] | None = None
    uncertified: bool = False

    def controller(self, mission: Mission) -> TrackingController:
        if self.kanayama is not None:
            gains = dict(zip(("kx", "ky", "ktheta"), self.kanayama))
            law, _ = make_controller("kanayama", kanayama=gains)
            return law
        law, _ = make_controller(
            "convex",
            self.gains_file,
            allow_uncertified=self.uncertified,
            reference=mission.reference,  # type: ignore[arg-type]
            duration=mission.duration,
            allow_clipping=True,
        )
        return law


def default_designs(scenario_kanayama: dict[str, float] | None = None) -> list[Design]:
    """The families of the module docstring; ``scenario_kanayama``: the scenario's own gains."""
    designs = [
        Design("kanayama", f"kanayama ({kx:g}, {ky:g}, {kt:g})", kanayama=(kx, ky, kt))
        for kx in KANAYAMA_GRID[0]
        for ky in KANAYAMA_GRID[1]
        for kt in KANAYAMA_GRID[2]
    ]
    designs.append(Design("kanayama", "kanayama default (1, 25, 10)", kanayama=(1.0, 25.0, 10.0)))
    if scenario_kanayama:
        k = tuple(float(scenario_kanayama[n]) for n in ("kx", "ky", "ktheta"))
        designs.append(Design("kanayama", f"kanayama scenario ({k[0]:.3g}, {k[1]:.3g}, {k[2]:.3g})", kanayama=k))  # type: ignore[arg-type]
    gains = share_path("cmas_leader", "gains")
    bounded = ["bounded.json"] + sorted(
        (p.name for p in gains.glob("bounded-scale-*.json")), key=lambda n: float(n[len("bounded-scale-") : -5])
    )
    repaired = ["repaired.json"] + sorted(
        (p.name for p in gains.glob("repaired-effort-energy-*.json")),
        key=lambda n: float(n[len("repaired-effort-energy-") : -5]),
    )
    designs += [Design("convex bounded", n[:-5], str(gains / n)) for n in bounded]
    designs += [Design("convex repaired", n[:-5], str(gains / n)) for n in repaired]
    designs.append(
        Design("convex appendix (uncertified)", "paper-appendix", str(gains / "paper-appendix.json"), uncertified=True)
    )
    return designs


@dataclass(frozen=True)
class FrontPoint:
    design: Design
    evaluation: Evaluation
    non_dominated: bool

    def objectives(self) -> tuple[float, ...]:
        e = self.evaluation
        return (e.rms, e.peak_v, e.peak_omega, e.energy)

    def to_dict(self) -> dict:
        return {
            "family": self.design.family,
            "name": self.design.name,
            "gains_file": Path(self.design.gains_file).name if self.design.gains_file else None,
            "kanayama": list(self.design.kanayama) if self.design.kanayama else None,
            "non_dominated": self.non_dominated,
            **self.evaluation.to_dict(),
        }


def non_dominated(objectives: Sequence[Sequence[float]]) -> list[bool]:
    """For each point (objectives to minimize), True when no other point is at most it in every
    objective and lower in one. A point with a non-finite objective (a design that diverged) is
    never marked: NaN compares false both ways, so it would otherwise count as non-dominated."""
    a = np.asarray(objectives, dtype=float)
    out = []
    for row in a:
        dominated = np.any(np.all(a <= row, axis=1) & np.any(a < row, axis=1))
        out.append(bool(np.all(np.isfinite(row))) and not bool(dominated))
    return out


def run_front(
    mission: Mission, designs: Sequence[Design], progress: Callable[[str], None] | None = None
) -> list[FrontPoint]:
    """Evaluate every design on ``mission`` and mark the non-dominated ones."""
    evaluations = []
    for k, design in enumerate(designs):
        evaluations.append(evaluate(design.controller(mission), mission))
        if progress and (k + 1) % 10 == 0:
            progress(f"front: {mission.name}: {k + 1} of {len(designs)} designs")
    flags = non_dominated([(e.rms, e.peak_v, e.peak_omega, e.energy) for e in evaluations])
    return [FrontPoint(d, e, f) for d, e, f in zip(designs, evaluations, flags)]


def two_d_front(points: Sequence[FrontPoint], effort: str) -> list[FrontPoint]:
    """The points on the (effort, RMS) front, by increasing effort: each has a lower RMS than every
    point of smaller or equal effort."""
    ordered = sorted(points, key=lambda p: (getattr(p.evaluation, effort), p.evaluation.rms))
    front, best = [], math.inf
    for p in ordered:
        if p.evaluation.rms < best * (1 - 1e-9):
            front.append(p)
            best = p.evaluation.rms
    return front


def describe(points: Sequence[FrontPoint]) -> list[str]:
    """In words, for each effort measure: which family holds the (effort, RMS) front over which
    range of effort, and with what RMS."""
    lines = []
    for effort, (label, unit) in EFFORTS.items():
        front = two_d_front(points, effort)
        runs: list[list[FrontPoint]] = []
        for p in front:
            if runs and runs[-1][0].design.family == p.design.family:
                runs[-1].append(p)
            else:
                runs.append([p])
        parts = []
        for k, run in enumerate(runs):
            lo = getattr(run[0].evaluation, effort)
            hi = getattr(runs[k + 1][0].evaluation, effort) if k + 1 < len(runs) else math.inf
            u = f" {unit}" if unit else ""
            span = f"from {lo:.3g}{u}" + (f" to {hi:.3g}{u}" if math.isfinite(hi) else " up")
            rms = f"RMS {run[0].evaluation.rms:.4g}" + (
                f" down to {run[-1].evaluation.rms:.4g} m" if len(run) > 1 else " m"
            )
            parts.append(f"{run[0].design.family} {span} ({rms}; {len(run)} design{'s' if len(run) > 1 else ''})")
        lines.append(f"against {label}: " + "; then ".join(parts) + ".")
    by_family: dict[str, int] = {}
    for p in points:
        if p.non_dominated:
            by_family[p.design.family] = by_family.get(p.design.family, 0) + 1
    counts = ", ".join(f"{f}: {n}" for f, n in sorted(by_family.items(), key=lambda x: -x[1]))
    lines.append(f"non-dominated in (RMS, peak |v|, peak |ω|, energy) together: {counts}.")
    return lines


def equal_budget_table(
    points: Sequence[FrontPoint], budgets: Sequence[tuple[float, float]]
) -> list[tuple[tuple[float, float], str, FrontPoint | None]]:
    """For each (peak |v|, peak |omega|) budget and family: the family's design of least RMS whose
    command stays within the budget (None: none does)."""
    families = list(dict.fromkeys(p.design.family for p in points))
    rows = []
    for budget in budgets:
        for family in families:
            within = [
                p
                for p in points
                if p.design.family == family
                and p.evaluation.peak_v <= budget[0] * (1 + 1e-9)
                and p.evaluation.peak_omega <= budget[1] * (1 + 1e-9)
            ]
            rows.append((budget, family, min(within, key=lambda p: p.evaluation.rms) if within else None))
    return rows
