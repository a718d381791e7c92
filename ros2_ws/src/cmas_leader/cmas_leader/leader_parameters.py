"""The leader node's own parameters (:class:`cmas_leader.leader_node.LeaderNode`; those of every
agent are in :mod:`cmas_common.agent_parameters`), as one table (ROS-free: the scenario layer
takes its defaults from here).

The reference is one parameter per key of a scenario's ``reference:`` (``reference.type``,
``reference.radius``...; the waypoints as one flat array [x0, y0, x1, y1, ...]); a key not given
takes the trajectory's own default. Kanayama's gains default to the law's own."""

from __future__ import annotations

import inspect
import math

from cmas_common.parameters import ParameterSpec, Table
from cmas_leader.controllers import CONTROLLERS
from cmas_leader.kanayama import KanayamaController

INF = math.inf
_KANAYAMA = inspect.signature(KanayamaController).parameters

PARAMETERS: Table = (
    ParameterSpec("controller", "convex", "the tracking law", constraints=f"one of {', '.join(CONTROLLERS)}"),
    ParameterSpec("gains_file", "", "the convex law's gain file, loaded and verified at start"),
    ParameterSpec("allow_uncertified", False, "accept a gain file marked uncertified, with a warning"),
    ParameterSpec(
        "allow_clipping", False, "accept a gain file whose scheduling box misses the reference's v_r or omega_r"
    ),
    ParameterSpec(
        "duration",
        0.0,
        "the mission's length the gain file's scheduling box must cover (0: one period of the reference)",
        "s",
        (0.0, INF),
    ),
    ParameterSpec("tracking_error_readers", 0, "readers of tracking_error awaited by ~/ready", range=(0, 2**31 - 1)),
    ParameterSpec(
        "kanayama.kx", _KANAYAMA["kx"].default, "Kanayama's gain on the along-track error", "1/s", (0.0, INF)
    ),
    ParameterSpec(
        "kanayama.ky", _KANAYAMA["ky"].default, "Kanayama's gain on the cross-track error", "1/m^2", (0.0, INF)
    ),
    ParameterSpec(
        "kanayama.ktheta", _KANAYAMA["ktheta"].default, "Kanayama's gain on the heading error", "1/m", (0.0, INF)
    ),
)

#: The reference trajectory, one parameter per key (none has a default here: the trajectory's own).
REFERENCE: Table = (
    ParameterSpec(
        "reference.type", None, "the reference's kind", kind="string", constraints="circle, lemniscate or waypoints"
    ),
    ParameterSpec("reference.center", None, "circle, lemniscate: the center [x, y]", "m", kind="double_array"),
    ParameterSpec("reference.radius", None, "circle: the radius", "m", (0.0, INF), kind="double"),
    ParameterSpec(
        "reference.speed", None, "circle, waypoints: the speed along the path", "m/s", (0.0, INF), kind="double"
    ),
    ParameterSpec(
        "reference.direction",
        None,
        "circle, lemniscate: +1 counter-clockwise, -1 clockwise",
        range=(-1, 1),
        kind="integer",
    ),
    ParameterSpec("reference.start_phase", None, "circle, lemniscate: the phase at t = 0", "rad", kind="double"),
    ParameterSpec("reference.width", None, "lemniscate: the width", "m", (0.0, INF), kind="double"),
    ParameterSpec("reference.height", None, "lemniscate: the height", "m", (0.0, INF), kind="double"),
    ParameterSpec("reference.period", None, "lemniscate: the time of one lap", "s", (0.0, INF), kind="double"),
    ParameterSpec(
        "reference.waypoints", None, "waypoints: the points, flat [x0, y0, x1, y1, ...]", "m", kind="double_array"
    ),
    ParameterSpec("reference.closed", None, "waypoints: the path returns to its first point", kind="bool"),
)
