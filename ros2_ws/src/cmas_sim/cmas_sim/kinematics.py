"""Unicycle kinematics of a differential-drive robot, eq. (4) of the paper (ROS-free).

Poses are (x, y, phi) with phi **unwrapped**: the integrator never wraps the heading, so it grows
by 2*pi per lap on a circle, as the consensus protocol and the leader's reference expect.
Everything is vectorised over robots: a pose array of shape (3,) or (N, 3) with v and omega
scalars or arrays of shape (N,).

Non-finite input is refused: :func:`rk4_step` raises ``ValueError`` naming the offending robots,
so a broken controller cannot silently turn the simulated state into NaN. The simulator node
decides what to do (log, stop the robot). Actuator limits live in ``cmas_common.actuators``
(``ActuatorLimits.saturate``, which refuses non-finite commands the same way), shared by the
controllers and the simulator.
"""

from __future__ import annotations

import math

import numpy as np

from cmas_common.actuators import require_finite

__all__ = ["rk4_step", "unicycle_rhs"]


def unicycle_rhs(pose: np.ndarray, v, omega) -> np.ndarray:
    """Eq. (4): d/dt (x, y, phi) = (v cos phi, v sin phi, omega), for pose (3,) or (N, 3)."""
    pose = np.asarray(pose, dtype=float)
    shape = pose.shape[:-1]
    return _rhs(
        pose, np.broadcast_to(np.asarray(v, dtype=float), shape), np.broadcast_to(np.asarray(omega, dtype=float), shape)
    )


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
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt: expected a positive finite step, got {dt!r}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps: expected a positive integer, got {steps!r}")
    pose = np.array(pose, dtype=float)
    if pose.shape[-1:] != (3,) or pose.ndim > 2:
        raise ValueError(f"pose: expected shape (3,) or (N, 3), got {pose.shape}")
    v = np.broadcast_to(np.asarray(v, dtype=float), pose.shape[:-1])
    omega = np.broadcast_to(np.asarray(omega, dtype=float), pose.shape[:-1])
    require_finite(pose=pose, v=v, omega=omega)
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
