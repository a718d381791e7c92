"""Unicycle kinematics of a differential-drive robot, eq. (4) of the paper (ROS-free).

Poses are (x, y, phi) with phi **unwrapped**: the integrator never wraps the heading, so it grows
by 2*pi per lap on a circle, as the consensus protocol and the leader's reference expect.
Everything is vectorised over robots: a pose array of shape (3,) or (N, 3) with v and omega
scalars or arrays of shape (N,).

Non-finite input is refused: :func:`rk4_step` and :meth:`ActuatorLimits.saturate` raise
``ValueError`` naming the offending robots, so a broken controller cannot silently turn the
simulated state into NaN. The simulator node decides what to do (log, stop the robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['ActuatorLimits', 'rk4_step', 'unicycle_rhs']


def unicycle_rhs(pose: np.ndarray, v, omega) -> np.ndarray:
    """Eq. (4): d/dt (x, y, phi) = (v cos phi, v sin phi, omega), for pose (3,) or (N, 3)."""
    pose = np.asarray(pose, dtype=float)
    shape = pose.shape[:-1]
    return _rhs(pose, np.broadcast_to(np.asarray(v, dtype=float), shape),
                np.broadcast_to(np.asarray(omega, dtype=float), shape))


def rk4_step(pose: np.ndarray, v, omega, dt: float, steps: int = 1) -> np.ndarray:
    """Classical Runge-Kutta integration of eq. (4) with (v, omega) held constant.

    Parameters
    ----------
    pose : (3,) or (N, 3) array of (x, y, phi); phi unwrapped.
    v, omega : scalars or (N,) arrays, m/s and rad/s.
    dt : step, s, > 0.
    steps : number of RK4 steps of ``dt`` to take with the same input (a zero-order hold over
        ``steps * dt``); 1 by default.

    Returns
    -------
    The pose after ``steps * dt``, same shape as ``pose`` (a new array); phi not wrapped.

    Raises
    ------
    ValueError
        If ``dt`` is not a positive finite number, ``steps`` not a positive integer, the pose
        shape wrong, or any pose, v or omega non-finite.
    """
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) \
            or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f'dt: expected a positive finite step, got {dt!r}')
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f'steps: expected a positive integer, got {steps!r}')
    pose = np.array(pose, dtype=float)
    if pose.shape[-1:] != (3,) or pose.ndim > 2:
        raise ValueError(f'pose: expected shape (3,) or (N, 3), got {pose.shape}')
    v = np.broadcast_to(np.asarray(v, dtype=float), pose.shape[:-1])
    omega = np.broadcast_to(np.asarray(omega, dtype=float), pose.shape[:-1])
    _require_finite(pose=pose, v=v, omega=omega)
    half, sixth = 0.5 * dt, dt / 6.0
    for _ in range(steps):
        k1 = _rhs(pose, v, omega)
        k2 = _rhs(pose + half * k1, v, omega)
        k3 = _rhs(pose + half * k2, v, omega)
        k4 = _rhs(pose + dt * k3, v, omega)
        pose = pose + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return pose


def _rhs(pose: np.ndarray, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Eq. (4) for already validated, broadcast arrays."""
    out = np.empty_like(pose)
    phi = pose[..., 2]
    out[..., 0] = v * np.cos(phi)
    out[..., 1] = v * np.sin(phi)
    out[..., 2] = omega
    return out


@dataclass(frozen=True)
class ActuatorLimits:
    """Symmetric bounds |v| <= v_max (m/s), |omega| <= omega_max (rad/s).

    ``None`` or ``math.inf`` means no limit on that input; ``ActuatorLimits()`` limits nothing.
    A TurtleBot3 Burger is ``ActuatorLimits(0.22, 2.84)``.
    """

    v_max: float | None = None
    omega_max: float | None = None

    def __post_init__(self):
        for name in ('v_max', 'omega_max'):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or math.isnan(value) or value <= 0:
                raise ValueError(f'{name}: expected a positive number, inf or None, '
                                 f'got {value!r}')
            object.__setattr__(self, name, float(value))

    @property
    def limited(self) -> bool:
        """True when at least one input is bounded."""
        return any(b is not None and math.isfinite(b) for b in (self.v_max, self.omega_max))

    def saturate(self, v, omega):
        """(v, omega) clipped to the bounds, each component independently (scalars or arrays).

        Raises ``ValueError`` on non-finite input.
        """
        v_arr = np.asarray(v, dtype=float)
        omega_arr = np.asarray(omega, dtype=float)
        _require_finite(v=v_arr, omega=omega_arr)
        v_out = _clip(v_arr, self.v_max)
        omega_out = _clip(omega_arr, self.omega_max)
        if v_out.ndim == 0 and omega_out.ndim == 0:
            return float(v_out), float(omega_out)
        return v_out, omega_out


def _clip(value: np.ndarray, bound: float | None) -> np.ndarray:
    return value if bound is None else np.clip(value, -bound, bound)


def _require_finite(**arrays: np.ndarray) -> None:
    for name, array in arrays.items():
        bad = ~np.isfinite(array)
        if np.any(bad):
            if array.ndim == 0:
                raise ValueError(f'{name}: non-finite value {float(array)!r}')
            rows = np.unique(np.nonzero(bad)[0]).tolist()
            raise ValueError(f'{name}: non-finite value for robot(s) {rows}')
