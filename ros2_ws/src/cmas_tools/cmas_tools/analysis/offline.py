"""Offline closed-loop simulation of one tracking robot (ROS-free).

This is the reference the distributed ROS system is measured against, so it does what the
nodes do and nothing more: the simulator counts physics steps of 1 / physics_rate, and control
instant k is step k * (physics_rate / control_rate). There the controller sees what a node sees
(:mod:`cmas_common.wire`): the time read back from a nanosecond stamp, the position, and the
heading read back from a planar quaternion and unwrapped. It samples the reference at that time;
its command is saturated by the actuator limits (when given) and held constant until the next
instant while the unicycle is integrated by RK4 at the physics rate. Run arrays are recorded at
the control instants, as the agent publishes them. So a clean lockstep ``cmas run`` gives the
leader of this simulation bit for bit (tests/tools/test_lockstep.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.angles import HeadingUnwrapper
from cmas_common.wire import heading_through_quaternion, time_through_stamp
from cmas_leader.tracking import TrackingController
from cmas_sim.kinematics import rk4_step
from cmas_sim.rates import whole_ratio

__all__ = ["TrackingRun", "simulate_tracking"]


@dataclass(frozen=True)
class TrackingRun:
    """One closed-loop run, sampled at the n control instants.

    Attributes
    ----------
    controller : the controller's ``name``.
    t : (n,) control instants, s, as a node reads them from the odometry's stamp.
    pose : (n, 3) robot pose (x, y, phi unwrapped) at each instant, as the controller saw it
        (the heading through a quaternion: within 1e-15 rad of the integrator's).
    reference : (n, 3) reference pose (x_r, y_r, phi_r).
    reference_velocity : (n, 2) (v_r, omega_r).
    command : (n, 2) (v, omega) as sent to the robot, after saturation, held until the next instant.
    command_raw : (n, 2) (v, omega) as the controller computed it.
    error : (n, 4) [e_x, e_y, e_s, e_c] of eq. (13) (robot frame).
    zeta_clipped : (n,) True where the controller clipped its scheduling vector.
    control_rate, physics_rate : Hz.
    limits : the actuator limits applied (``ActuatorLimits()`` for none).
    """

    controller: str
    t: np.ndarray
    pose: np.ndarray
    reference: np.ndarray
    reference_velocity: np.ndarray
    command: np.ndarray
    command_raw: np.ndarray
    error: np.ndarray
    zeta_clipped: np.ndarray
    control_rate: float
    physics_rate: float
    limits: ActuatorLimits

    @property
    def world_error(self) -> np.ndarray:
        """(n, 2) position error reference - robot in the world frame (x, y), m."""
        return self.reference[:, :2] - self.pose[:, :2]


def simulate_tracking(
    controller: TrackingController,
    reference,
    pose0,
    duration: float,
    control_rate: float = 50.0,
    physics_rate: float = 200.0,
    limits: ActuatorLimits | None = None,
) -> TrackingRun:
    """Simulate one robot tracking ``reference`` under ``controller``.

    Parameters
    ----------
    controller : anything with ``name`` and ``command(pose, ref) -> ControlOutput``.
    reference : a trajectory with ``sample(t)`` (see ``cmas_leader.trajectories``).
    pose0 : initial pose (x, y, phi).
    duration : s, > 0. There is a control instant for every k with k / control_rate <= duration
        (to within 1e-9 s).
    control_rate : Hz, > 0.
    physics_rate : Hz; an integer multiple of ``control_rate``.
    limits : actuator limits applied to every command, or None for none.

    Returns
    -------
    TrackingRun
    """
    pose, substeps = _checked(pose0, duration, control_rate, physics_rate)
    limits = limits if limits is not None else ActuatorLimits()
    dt_physics = 1.0 / physics_rate

    n = int(math.floor(duration * control_rate + 1e-9)) + 1
    t = np.empty(n)
    samples = []
    poses = np.empty((n, 3))
    commands = np.empty((n, 2))
    commands_raw = np.empty((n, 2))
    errors = np.empty((n, 4))
    clipped = np.zeros(n, dtype=bool)
    heading = HeadingUnwrapper()

    for k in range(n):
        t[k] = time_through_stamp((k * substeps) * dt_physics)
        seen = np.array([pose[0], pose[1], heading(heading_through_quaternion(float(pose[2])))])
        sample = reference.sample(t[k])
        out = controller.command(seen, sample)
        v, omega = limits.saturate(out.v, out.omega)
        poses[k] = seen
        samples.append(sample)
        commands_raw[k] = out.v, out.omega
        commands[k] = v, omega
        errors[k] = out.error
        clipped[k] = out.zeta_clipped
        if k + 1 < n:
            pose = rk4_step(pose, v, omega, dt_physics, steps=substeps)
    ref = np.array([(s.x, s.y, s.phi, s.v, s.omega) for s in samples]).reshape(n, 5)

    return TrackingRun(
        controller=controller.name,
        t=t,
        pose=poses,
        reference=ref[:, :3],
        reference_velocity=ref[:, 3:],
        command=commands,
        command_raw=commands_raw,
        error=errors,
        zeta_clipped=clipped,
        control_rate=float(control_rate),
        physics_rate=float(physics_rate),
        limits=limits,
    )


def _checked(pose0, duration, control_rate, physics_rate) -> tuple[np.ndarray, int]:
    """:func:`simulate_tracking`'s start pose as an array and its physics substeps per control
    period, its arguments checked (ValueError naming the argument)."""
    pose = np.array(pose0, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"pose0: expected three finite numbers (x, y, phi), got {pose0!r}")
    for name, value in (("duration", duration), ("control_rate", control_rate), ("physics_rate", physics_rate)):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float, np.floating))
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f"{name}: expected a positive number, got {value!r}")
    substeps = whole_ratio(physics_rate, control_rate)
    if substeps is None:
        raise ValueError(
            f"physics_rate: expected an integer multiple of control_rate ({control_rate} Hz), got {physics_rate} Hz"
        )
    return pose, substeps
