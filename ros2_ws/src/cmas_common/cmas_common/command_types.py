"""The two messages a robot takes on ``cmd_vel``: geometry_msgs/Twist (TurtleBot3, Gazebo's
diff-drive, Nav2, cmas_sim) and geometry_msgs/TwistStamped (ROS 2 Jazzy's
``diff_drive_controller``, which takes no other), built and read here for every node that sends or
reads a command."""

from __future__ import annotations

from geometry_msgs.msg import Twist, TwistStamped

from cmas_common.agent_parameters import CMD_VEL_TYPES

#: ``cmd_vel_type`` -> its message class.
COMMAND_TYPES = dict(zip(CMD_VEL_TYPES, (Twist, TwistStamped), strict=True))


def command_class(kind: str) -> type:
    """The message class of a ``cmd_vel_type``; a ValueError naming the choices for anything else."""
    if kind not in COMMAND_TYPES:
        raise ValueError(f"cmd_vel_type: expected one of {', '.join(COMMAND_TYPES)}, got {kind!r}")
    return COMMAND_TYPES[kind]


def command_message(kind: str, v: float, omega: float, stamp=None, frame_id: str = ""):
    """The command (``v``, ``omega``) as a message of ``kind``; a TwistStamped has the header
    ``stamp`` (builtin_interfaces Time) and ``frame_id``."""
    if command_class(kind) is Twist:
        twist = Twist()
        twist.linear.x, twist.angular.z = float(v), float(omega)
        return twist
    stamped = TwistStamped()
    if stamp is not None:
        stamped.header.stamp = stamp
    stamped.header.frame_id = frame_id
    stamped.twist.linear.x, stamped.twist.angular.z = float(v), float(omega)
    return stamped


def command_velocity(message) -> tuple[float, float]:
    """(linear.x, angular.z) of a Twist or a TwistStamped."""
    twist = getattr(message, "twist", message)
    return float(twist.linear.x), float(twist.angular.z)
