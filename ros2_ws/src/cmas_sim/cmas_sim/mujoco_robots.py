"""A team of TurtleBot3 Burger-like robots in one MuJoCo model (ROS-free): the physics backend.

Each robot is a free body (its frame at the wheel axle's centre, so its (x, y) is the base
footprint's) with the Burger's base box and mass, two driven wheels on hinge joints and a caster,
on a floor plane. The facts are the robot's public description (:class:`cmas_sim.burger.Burger`); what is assumed
is said there. Two choices follow measurements of quick tests on this model:

- the wheels are **spheres**: cylinder wheel geoms turned far less than commanded (1.0 rad for
  2.06) because their rim edges catch the floor;
- the caster's contact has ``priority="1"`` and ``condim="1"`` (frictionless): without priority
  MuJoCo takes the higher friction of the pair and the caster drags (0.079 m/s for 0.115).

Each wheel has a velocity actuator (a servo of gain ``servo_gain``, torque limited to
``motor_torque`` as the Dynamixel's stall torque bounds it); a unicycle command (v, omega) becomes
the wheel speeds ``(v -/+ omega b / 2) / r``. :class:`MujocoTeam` steps the model and gives each
robot's true pose (heading unwrapped) and body twist, and its encoder odometry
(:class:`cmas_sim.odometry.EncoderOdometry`), which drifts from the truth when the wheels slip.

The simulator node imports this module only for ``simulator: mujoco``, so the kinematic
simulator never loads MuJoCo.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from cmas_common.actuators import require_finite
from cmas_sim.burger import Burger
from cmas_sim.odometry import EncoderOdometry

__all__ = ["MujocoTeam", "team_xml"]

#: s of physics a team is given to settle on its wheels and caster before the mission starts
SETTLE_S = 0.2


def _robot_xml(i: int, pose: tuple[float, float, float], body: Burger) -> str:
    """One robot's body, its wheels and its caster."""
    x, y, phi = (float(c) for c in pose)
    r, half = body.wheel_radius, body.wheel_separation / 2.0
    bx, by, bz = (s / 2.0 for s in body.base_size)
    caster = r - body.caster_drop  # the caster's radius: it touches the floor
    friction = f'friction="{body.friction:g} 0.005 0.0001"'
    wheels = "".join(
        f'<body name="robot{i}_wheel_{side}" pos="0 {sign * half:g} 0">'
        f'<joint name="robot{i}_wheel_{side}" type="hinge" axis="0 1 0" armature="{body.armature:g}"/>'
        f'<geom type="sphere" size="{r:g}" mass="{body.wheel_mass:g}" {friction}/></body>'
        for side, sign in (("left", 1), ("right", -1))
    )
    return (
        f'<body name="robot{i}" pos="{x!r} {y!r} {r:g}" euler="0 0 {phi!r}"><freejoint name="robot{i}"/>'
        f'<geom name="robot{i}_base" type="box" size="{bx:g} {by:g} {bz:g}" '
        f'pos="{body.base_offset[0]:g} 0 {body.base_offset[1]:g}" mass="{body.base_mass:g}" contype="2" conaffinity="2"/>'
        f'<geom name="robot{i}_caster" type="sphere" size="{caster:g}" pos="{body.caster_x:g} 0 {-body.caster_drop:g}" '
        f'mass="{body.caster_mass:g}" priority="1" condim="1" friction="0 0 0"/>{wheels}</body>'
    )


def team_xml(poses: np.ndarray, body: Burger, timestep: float) -> str:
    """The MJCF of a team at ``poses`` (n, 3) on a floor: robots' bases touch each other, their
    wheels and casters the floor; contacts stiff enough (time constant 4 ms) that a wheel sinks
    by about 0.15 mm."""
    robots = "".join(_robot_xml(i, tuple(pose), body) for i, pose in enumerate(np.asarray(poses, dtype=float)))
    torque = f"{body.motor_torque:g}"
    actuators = "".join(
        f'<velocity joint="robot{i}_wheel_{side}" kv="{body.servo_gain:g}" forcelimited="true" forcerange="-{torque} {torque}"/>'
        for i in range(len(poses))
        for side in ("left", "right")
    )
    return (
        f'<mujoco model="cmas_team"><compiler angle="radian"/><option timestep="{timestep!r}" integrator="implicitfast"/>'
        '<default><geom contype="1" conaffinity="1" solref="0.004 1"/></default>'
        f'<worldbody><geom name="floor" type="plane" size="0 0 1" friction="{body.friction:g} 0.005 0.0001"/>'
        f"{robots}</worldbody><actuator>{actuators}</actuator></mujoco>"
    )


class MujocoTeam:
    """Every robot of a team in one MuJoCo model, stepped ``dt`` s at a time (module docstring).

    ``poses``: (n, 3) start poses; each call of :meth:`step` holds the wheel speeds of a command
    for ``dt`` s in substeps of at most ``max_timestep`` s.
    """

    def __init__(self, poses: np.ndarray, dt: float, body: Burger | None = None, max_timestep: float = 0.001):
        if not (dt > 0 and max_timestep > 0):
            raise ValueError(f"mujoco: expected positive dt and max_timestep, got {dt}, {max_timestep}")
        self.body = body or Burger()
        start = np.array(poses, dtype=float).reshape(-1, 3)
        self.n, self.dt = len(start), float(dt)
        self.substeps = max(1, math.ceil(dt / max_timestep - 1e-9))
        self.model = mujoco.MjModel.from_xml_string(team_xml(start, self.body, dt / self.substeps))
        self.data = mujoco.MjData(self.model)
        joint = self.model.joint
        self._root = np.array([joint(f"robot{i}").qposadr[0] for i in range(self.n)])
        self._root_v = np.array([joint(f"robot{i}").dofadr[0] for i in range(self.n)])
        self._wheels = np.array(
            [[joint(f"robot{i}_wheel_{side}").qposadr[0] for side in ("left", "right")] for i in range(self.n)]
        )
        # settle on the contacts (they start unloaded) with the wheels held, then zero the encoders
        mujoco.mj_step(self.model, self.data, nstep=math.ceil(SETTLE_S / self.model.opt.timestep))
        self.data.time = 0.0
        self._heading = start[:, 2].copy()  # unwrapped
        self.odometry = EncoderOdometry(start, self.body.wheel_radius, self.body.wheel_separation)
        self.odometry.update(self.wheel_angles(), dt)

    def wheel_angles(self) -> np.ndarray:
        """(n, 2) wheel joint angles (rad, left and right): the encoders."""
        return self.data.qpos[self._wheels]

    @property
    def poses(self) -> np.ndarray:
        """(n, 3) true poses (x, y, phi) of the robots' axle centres, phi unwrapped."""
        q = self.data.qpos
        xy = np.column_stack([q[self._root], q[self._root + 1]])
        return np.column_stack([xy, self._heading])

    @property
    def twist(self) -> np.ndarray:
        """(n, 2) true body twist (v forward, omega) of each robot."""
        qv = self.data.qvel
        phi = self._heading
        v = qv[self._root_v] * np.cos(phi) + qv[self._root_v + 1] * np.sin(phi)
        return np.column_stack([v, qv[self._root_v + 5]])

    def step(self, v, omega) -> None:
        """Drive every robot with the unicycle command (v, omega) ((n,) or scalars) for ``dt`` s."""
        v = np.broadcast_to(np.asarray(v, dtype=float), (self.n,))
        omega = np.broadcast_to(np.asarray(omega, dtype=float), (self.n,))
        require_finite(v=v, omega=omega)
        left, right = self.body.wheel_speeds(v, omega)
        self.data.ctrl[:] = np.column_stack([left, right]).ravel()
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        self._heading += _wrap(self._yaw() - self._heading)
        self.odometry.update(self.wheel_angles(), self.dt)

    def _yaw(self) -> np.ndarray:
        """Each robot's heading in (-pi, pi] from its orientation quaternion."""
        q = self.data.qpos
        w, x, y, z = (q[self._root + k] for k in range(3, 7))
        return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi
