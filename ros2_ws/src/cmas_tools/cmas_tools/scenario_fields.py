"""What a scenario's fields may hold: the physical range of its numbers, and the form of its ids,
name and frames (ROS-free); :class:`ScenarioError`, the error naming the file and the field."""

from __future__ import annotations

import math
import re

from cmas_common.fields import FieldError, Fields


class ScenarioError(FieldError):
    """A scenario file that cannot be run; the message names the file and the field."""


#: The fastest rates a scenario may ask for (Hz): RK4 steps, and odometry and control.
MAX_PHYSICS_RATE = 10_000.0
MAX_CONTROL_RATE = 1_000.0

#: The physical range of a scenario's numbers. A value outside is a typo or a unit slip (a
#: 1e300 m/s speed, a 1e308 m pose), and would only show as an overflow, a dead node or a
#: meaningless result. Speeds: no ground robot does 100 m/s (a TurtleBot3 does 0.22); turn rates:
#: 100 rad/s is 16 turns a second (a TurtleBot3 does 2.84); positions and lengths: 1000 km around
#: the world frame's origin (float64 still resolves 1e-10 m there); angles (headings, phases):
#: 1000 rad, 159 turns; a mission: one day of simulated time; times inside it (timeouts, delays,
#: waits): an hour; graph weights and Kanayama gains: 1000 (the shipped ones are 1 to 17);
#: odometry noise: 100 m and pi rad of standard deviation; a drive's accelerations: 1000 m/s² and
#: rad/s² (a TurtleBot3 under Nav2's velocity smoother: 2.5 and 3.2).
MAX_SPEED = 100.0  # m/s
MAX_TURN_RATE = 100.0  # rad/s
MAX_ACCELERATION = 1000.0  # m/s², rad/s²
MAX_COORDINATE = 1e6  # m
MAX_ANGLE = 1000.0  # rad
MAX_DURATION = 86_400.0  # s
MAX_WAIT = 3_600.0  # s
MAX_WEIGHT = 1000.0
MAX_GAIN = 1000.0
MAX_POSITION_STD = 100.0  # m
MAX_HEADING_STD = math.pi  # rad
#: The magnitude bound of every other number of a scenario (the sections read by
#: cmas_common.impairments: network delays, disturbances), which have no range of their own here.
MAX_MAGNITUDE = 1e6

#: The reference's numbers by key: (minimum or None for > 0, maximum, unit).
_REFERENCE_RANGES: dict[str, tuple[float | None, float, str]] = {
    "radius": (None, MAX_COORDINATE, "m"),
    "speed": (None, MAX_SPEED, "m/s"),
    "width": (None, MAX_COORDINATE, "m"),
    "height": (None, MAX_COORDINATE, "m"),
    "period": (None, MAX_DURATION, "s"),
    "start_phase": (-MAX_ANGLE, MAX_ANGLE, "rad"),
}

#: A tf2 frame id: names of letters, digits and ``_`` joined by ``/``, no leading ``/`` (tf2
#: refuses one), as REP 105's ``odom``, ``map``, ``robot_1/base_link``.
_FRAME_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def frame_id(fields: Fields, key: str, default: str) -> str:
    """A frame id field (see :data:`_FRAME_ID`)."""
    frame = fields.text(key, default)
    if not _FRAME_ID.fullmatch(frame):
        fields.fail(
            key, f"expected a tf2 frame id (letters, digits, _ and / between names, no leading /), got {frame!r}"
        )
    return frame


def reference_ranges(reference: Fields) -> Fields:
    """``reference`` with each number it gives checked against its physical range
    (:data:`_REFERENCE_RANGES`; ``center`` and ``waypoints`` coordinates within
    :data:`MAX_COORDINATE`); its types and shapes are checked by the trajectory itself."""
    for key, (low, high, unit) in _REFERENCE_RANGES.items():
        if key in reference:
            reference.number(key, positive=low is None, minimum=low, maximum=high, unit=unit)
    points = [("center", reference.get("center", None))]
    waypoints = reference.get("waypoints", None)
    if isinstance(waypoints, (list, tuple)):
        points += [(f"waypoints[{i}]", point) for i, point in enumerate(waypoints)]
    for name, point in points:
        if isinstance(point, (list, tuple)):
            for i, value in enumerate(point):
                if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                    if not -MAX_COORDINATE <= value <= MAX_COORDINATE:
                        reference.fail(
                            f"{name}[{i}]",
                            f"expected a number in {-MAX_COORDINATE:g}..{MAX_COORDINATE:g} m, got {value!r}",
                        )
    return reference


#: Names a run's other processes and namespaces take (their logs, statistics files and CPU
#: figures are filed by name), so no robot may be called so.
RESERVED_IDS = ("simulator", "recorder", "viz", "team", "cmas")

#: A robot id is a ROS namespace (``/<id>``), a part of frame ids (``<id>/base_link``) and of file
#: names (``logs/<id>.log``, ``stats/<id>.json``): one ROS name token, ASCII only (rcl refuses any
#: other letter), no ``__`` (reserved by ROS for its own names: ``__ns``, ``__node``), no trailing
#: ``_``.
_ROBOT_ID = re.compile(r"[A-Za-z](?:[A-Za-z0-9]|_(?=[A-Za-z0-9]))*")
#: The longest id: the longest ROS name a robot's node makes, its parameter service
#: ``/<id>/controller/set_parameters_atomically``, has 38 characters more and rcl allows 247
#: (RMW_TOPIC_MAX_NAME_LENGTH; an id of 210 characters is refused when the node starts), and the
#: longest file name, ``stats/.<id>.json.<8 random>.tmp`` of an atomic write, 19 more of 255 bytes
#: (``logs/<id>.restart-<k>.log`` 13 + the digits of k). 200 leaves room for a longer service name.
MAX_ROBOT_ID = 200


def robot_id(fields: Fields, key: str) -> str:
    value = fields.text(key)
    if not _ROBOT_ID.fullmatch(value) or len(value) > MAX_ROBOT_ID:
        shown = repr(value) if len(value) <= 60 else f"{value[:40]!r}... ({len(value)} characters)"
        fields.fail(
            key,
            f"expected a ROS name of at most {MAX_ROBOT_ID} characters: an ASCII letter, then ASCII letters, "
            f"digits and single underscores, not ending in _, got {shown}",
        )
    if value in RESERVED_IDS:
        fields.fail(
            key, f"{value!r} is taken by the run itself (reserved: {', '.join(RESERVED_IDS)}); choose another id"
        )
    return value


#: A scenario's name becomes a folder name (``runs/<name>-<date>``): one plain file name, never a path.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
_NAME_MAX = 100


def scenario_name(fields: Fields, stem: str) -> str:
    """The ``name`` field (default: the file's stem, made a plain file name): letters, digits and
    ``_ . + -``, starting with a letter or digit, so that it can only name a folder inside the
    runs folder (no ``/``, no ``..``)."""
    if "name" not in fields:
        return re.sub(r"[^A-Za-z0-9_.+-]", "_", stem).lstrip("._+-")[:_NAME_MAX] or "scenario"
    value = fields.text("name")
    if not _NAME.fullmatch(value) or len(value) > _NAME_MAX:
        fields.fail(
            "name",
            f"expected a plain name of at most {_NAME_MAX} letters, digits and _ . + - (it names the run "
            f"folder runs/<name>-<date>), starting with a letter or digit, got {value!r}",
        )
    return value
