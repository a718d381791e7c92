"""A TurtleBot3 Burger as facts (ROS-free): the physics backend's robot and the URDF tools see.

:class:`Burger` holds the robot's dimensions, masses and motors; the MuJoCo team
(:mod:`cmas_sim.mujoco_robots`) is built from it, and so is :func:`burger_urdf`, the robot's
``robot_description``, so the two cannot disagree. The URDF names its links as REP 105 and
turtlebot3_description do, each prefixed with the robot's id (``leader/base_footprint``,
``leader/base_link``, ``leader/wheel_left_link``, ...): a team's descriptions live in one TF tree.
Its wheels' joints turn about their y axis (the axle), at the axle's height above the footprint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Burger", "burger_urdf"]


@dataclass(frozen=True)
class Burger:
    """A TurtleBot3 Burger's dimensions (m), masses (kg) and motors, from its public description
    (turtlebot3_description's URDF and the XL430-W250 servo's data), except where marked."""

    wheel_radius: float = 0.033
    wheel_separation: float = 0.160
    wheel_width: float = 0.018
    base_mass: float = 0.8257  # base_link
    wheel_mass: float = 0.0285
    caster_mass: float = 0.005
    caster_x: float = -0.081  # behind the axle
    caster_drop: float = 0.027  # the caster's centre below the axle
    base_size: tuple[float, float, float] = (0.140, 0.140, 0.143)  # the base's collision box
    base_offset: tuple[float, float] = (-0.032, 0.047)  # its centre (x, z) from the axle's centre
    base_link_height: float = 0.010  # base_link above base_footprint
    motor_torque: float = 1.4  # N m, the XL430-W250's stall torque at the Burger's 11.1 V
    servo_gain: float = 1.0  # N m per rad/s of speed error (assumed: a stiff velocity servo)
    armature: float = 1e-2  # kg m^2 per wheel, the geared motor's reflected inertia (assumed: ~1.5e-7 rotor x 258.5^2)
    friction: float = 1.0  # sliding friction of the wheels on the floor (rubber on a hard floor)

    def wheel_speeds(self, v, omega) -> tuple[np.ndarray, np.ndarray]:
        """The (left, right) wheel speeds (rad/s) that drive the unicycle command (v, omega)."""
        half_turn = np.asarray(omega, dtype=float) * self.wheel_separation / 2.0
        v = np.asarray(v, dtype=float)
        return (v - half_turn) / self.wheel_radius, (v + half_turn) / self.wheel_radius

    @property
    def axle_in_base_link(self) -> float:
        """The axle's height in base_link (0.023 m: the wheel radius less base_link's height)."""
        return self.wheel_radius - self.base_link_height

    def wheel_origins(self) -> dict[str, tuple[float, float, float]]:
        """Each wheel joint's origin in base_link, by side."""
        half = self.wheel_separation / 2.0
        return {"left": (0.0, half, self.axle_in_base_link), "right": (0.0, -half, self.axle_in_base_link)}

    @property
    def caster_origin(self) -> tuple[float, float, float]:
        """The caster's centre in base_link."""
        return (self.caster_x, 0.0, self.axle_in_base_link - self.caster_drop)


def _inertial(mass: float, box: tuple[float, float, float], origin: str = "0 0 0") -> str:
    """A link's inertial block: ``mass`` spread as a solid box of ``box`` sides."""
    a, b, c = box
    ixx, iyy, izz = (mass * (p * p + q * q) / 12.0 for p, q in ((b, c), (a, c), (a, b)))
    return (
        f'<inertial><origin xyz="{origin}"/><mass value="{mass:g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>'
    )


def burger_urdf(robot: str, body: Burger | None = None) -> str:
    """The URDF of ``robot`` (its links prefixed ``<robot>/``) from the Burger's facts."""
    body = body or Burger()
    p = f"{robot}/"
    r, w = body.wheel_radius, body.wheel_width
    base_z = body.base_offset[1] + body.axle_in_base_link  # the box's centre in base_link (0.070 m)
    box = " ".join(f"{s:g}" for s in body.base_size)
    base_origin = f"{body.base_offset[0]:g} 0 {base_z:g}"
    links = [
        f'<link name="{p}base_footprint"/>',
        f'<joint name="{p}base_joint" type="fixed"><parent link="{p}base_footprint"/><child link="{p}base_link"/>'
        f'<origin xyz="0 0 {body.base_link_height:g}"/></joint>',
        f'<link name="{p}base_link"><visual><origin xyz="{base_origin}"/><geometry><box size="{box}"/></geometry>'
        f'<material name="dark"><color rgba="0.25 0.25 0.25 1"/></material></visual>'
        f'<collision><origin xyz="{base_origin}"/><geometry><box size="{box}"/></geometry></collision>'
        f"{_inertial(body.base_mass, body.base_size, base_origin)}</link>",
    ]
    for side, (x, y, z) in body.wheel_origins().items():
        cylinder = (
            f'<origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="{r:g}" length="{w:g}"/></geometry>'
        )
        links += [
            f'<joint name="{p}wheel_{side}_joint" type="continuous"><parent link="{p}base_link"/>'
            f'<child link="{p}wheel_{side}_link"/><origin xyz="{x:g} {y:g} {z:g}"/><axis xyz="0 1 0"/></joint>',
            f'<link name="{p}wheel_{side}_link"><visual>{cylinder}<material name="black"><color rgba="0.05 0.05 0.05 1"/>'
            f"</material></visual><collision>{cylinder}</collision>{_inertial(body.wheel_mass, (2 * r, w, 2 * r))}</link>",
        ]
    caster = body.wheel_radius - body.caster_drop
    cx, cy, cz = body.caster_origin
    links += [
        f'<joint name="{p}caster_back_joint" type="fixed"><parent link="{p}base_link"/>'
        f'<child link="{p}caster_back_link"/><origin xyz="{cx:g} {cy:g} {cz:g}"/></joint>',
        f'<link name="{p}caster_back_link"><visual><geometry><sphere radius="{caster:g}"/></geometry></visual>'
        f'<collision><geometry><sphere radius="{caster:g}"/></geometry></collision>'
        f"{_inertial(body.caster_mass, (2 * caster,) * 3)}</link>",
    ]
    return f'<?xml version="1.0"?>\n<robot name="{robot}">{"".join(links)}</robot>\n'
