"""Actuator limits of a differential-drive robot (ROS-free).

The controllers saturate what they send, and the simulator what it applies, with
:class:`ActuatorLimits`. :class:`AccelerationLimits` is the robot's drive: the simulator ramps
what it applies towards the command at most that fast (the controllers do not know it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Self

import numpy as np

__all__ = ["AccelerationLimits", "ActuatorLimits", "require_finite"]


class _Bounds:
    """A pair of symmetric bounds on (v, omega), each a positive float or None (no bound): the
    checks, the reading from ROS parameters and ``limited`` of both kinds of limits."""

    def __post_init__(self):
        for name in _names(self):
            value = getattr(self, name)
            if value is None:
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.floating))
                or math.isnan(value)
                or value <= 0
            ):
                raise ValueError(f"{name}: expected a positive number, inf or None, got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_parameters(cls, v_bound: float, omega_bound: float) -> Self:
        """From ROS parameters, which cannot be null: 0 (or less) means unlimited."""
        values = float(v_bound), float(omega_bound)
        return cls(*(value if value > 0 else None for value in values))

    @property
    def limited(self) -> bool:
        """True when at least one of the two is bounded."""
        return any(b is not None and math.isfinite(b) for b in (getattr(self, n) for n in _names(self)))


def _names(bounds) -> tuple[str, ...]:
    return tuple(f.name for f in fields(bounds))


@dataclass(frozen=True)
class ActuatorLimits(_Bounds):
    """Symmetric bounds |v| <= v_max (m/s), |omega| <= omega_max (rad/s).

    ``None`` or ``math.inf`` means no limit on that input; ``ActuatorLimits()`` limits nothing.
    A TurtleBot3 Burger is ``ActuatorLimits(0.22, 2.84)``.
    """

    v_max: float | None = None
    omega_max: float | None = None

    def saturate(self, v, omega):
        """(v, omega) clipped to the bounds, each component independently (scalars or arrays).

        Raises ``ValueError`` on non-finite input.
        """
        if isinstance(v, float) and isinstance(omega, float):  # one robot's step: no arrays (the same result)
            if not math.isfinite(v):
                raise ValueError(f"v: non-finite value {float(v)!r}")
            if not math.isfinite(omega):
                raise ValueError(f"omega: non-finite value {float(omega)!r}")
            if self.v_max is not None:
                v = min(max(v, -self.v_max), self.v_max)
            if self.omega_max is not None:
                omega = min(max(omega, -self.omega_max), self.omega_max)
            return float(v), float(omega)
        v_arr = np.asarray(v, dtype=float)
        omega_arr = np.asarray(omega, dtype=float)
        require_finite(v=v_arr, omega=omega_arr)
        v_out = _clip(v_arr, self.v_max)
        omega_out = _clip(omega_arr, self.omega_max)
        if v_out.ndim == 0 and omega_out.ndim == 0:
            return float(v_out), float(omega_out)
        return v_out, omega_out


@dataclass(frozen=True)
class AccelerationLimits(_Bounds):
    """A robot's drive: |dv/dt| <= v_accel_max (m/s²), |domega/dt| <= omega_accel_max (rad/s²).

    ``None`` or ``math.inf`` means no limit. What the drive does is :meth:`ramp`: at each physics
    step the velocity applied moves towards the command by at most the limit times the step, in
    speeding up and in slowing down alike (a stop too: a robot brakes at the limit). Nav2's velocity
    smoother defaults are ``AccelerationLimits(2.5, 3.2)``.
    """

    v_accel_max: float | None = None
    omega_accel_max: float | None = None

    def ramp(self, applied: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(v, omega) (n,) each moved from ``applied`` (n, 2: the last step's v, omega) by at most
        the limit times ``dt`` (s)."""
        require_finite(v=np.asarray(v, dtype=float), omega=np.asarray(omega, dtype=float))
        return (
            _towards(applied[:, 0], np.asarray(v, dtype=float), self.v_accel_max, dt),
            _towards(applied[:, 1], np.asarray(omega, dtype=float), self.omega_accel_max, dt),
        )


def _towards(start: np.ndarray, goal: np.ndarray, rate: float | None, dt: float) -> np.ndarray:
    return goal if rate is None else start + np.clip(goal - start, -rate * dt, rate * dt)


def _clip(value: np.ndarray, bound: float | None) -> np.ndarray:
    return value if bound is None else np.clip(value, -bound, bound)


def require_finite(**arrays: np.ndarray) -> None:
    """Raise ValueError naming the array (and the robots, for arrays) holding a non-finite value."""
    for name, array in arrays.items():
        bad = ~np.isfinite(array)
        if np.any(bad):
            if array.ndim == 0:
                raise ValueError(f"{name}: non-finite value {float(array)!r}")
            rows = np.unique(np.nonzero(bad)[0]).tolist()
            raise ValueError(f"{name}: non-finite value for robot(s) {rows}")
