"""How a scenario's team works as a team (ROS-free): the followers' protocol, the leader observer,
the formation's places and the collision-safety filter.

``protocol: paper`` (the default) is Section 5's consensus on heading and speed;
``observer: {gain: k}`` adds the distributed leader observer to it, whose turn-rate estimate is
fed forward so the steady heading lag goes away (:mod:`cmas_follower.leader_observer`).
``protocol: formation`` drives every follower to its ``place`` (an offset [a_x, a_y] m in the
leader's frame, given in each follower's entry) with the observer's estimate of the leader
(:mod:`cmas_follower.formation`); the places must be held within 0.9 of the limits
(:func:`cmas_follower.formation.check_formation`).

The safety filter (:mod:`cmas_common.safety`) is on when ``safety.min_distance`` is given (and,
with robots outside cmas, by default: 0.3 m, unless ``safety.filter: false``): every
agent filters its command, last, against the robots its simulated range sensor reports within
``safety.sensing_range`` (the simulator's ``surroundings``), the scenario's ``obstacles``
(circles [x, y, r]) and an optional ``arena`` [x_min, x_max, y_min, y_max]. ``footprint`` (m,
the robot's diameter) is what the simulator counts a collision by: two centres closer than it.

A team of different robots: a follower's entry may give its own ``footprint`` (m) and ``limits``
({v_max, omega_max}; the scenario's ``limits`` are the leader's and every other robot's), the
leader's entry its ``footprint``. Then two robots i and j count as touching when their centres
are closer than (f_i + f_j) / 2, and the filter keeps them min_distance + (f_i + f_j) / 2 -
footprint apart (the clearance min_distance - footprint between their bodies): every agent knows
the team's footprints and limits by id (:class:`cmas_common.safety_layer.TeamBodies`), as it
knows the obstacles.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cmas_common.actuators import ActuatorLimits
from cmas_common.fields import MISSING, Fields
from cmas_follower.formation import FormationError, check_formation
from cmas_tools.scenario_fields import MAX_COORDINATE, MAX_GAIN, MAX_SPEED, MAX_TURN_RATE, MAX_WAIT

if TYPE_CHECKING:
    from cmas_tools.scenario import Scenario

__all__ = ["BODY_KEYS", "FILTER_KEYS", "PROTOCOLS", "RobotBody", "SafetySpec", "TeamSpec", "team_spec"]

PROTOCOLS = ("paper", "formation")

#: TurtleBot3 Burger: 0.178 m across (its published footprint).
DEFAULT_FOOTPRINT = 0.178
#: The distance the filter keeps between Burgers' centres when a run with robots outside cmas
#: gives none (``cmas run --external-robots``).
DEFAULT_MIN_DISTANCE = 0.3


@dataclass(frozen=True)
class SafetySpec:
    """The safety filter's settings (``safety:`` keys beside the timeouts); lengths in m."""

    min_distance: float
    footprint: float = DEFAULT_FOOTPRINT
    sensing_range: float = 2.0
    look_ahead: float = 0.05
    look_aside: float = 0.05
    barrier_gain: float = 10.0
    localization_error: float = 0.0
    deadlock_breaker: bool = True
    sensing_delay: float = 0.0
    sensing_loss: float = 0.0
    sensing_seed: int = 0
    obstacles: tuple[tuple[float, float, float], ...] = ()
    arena: tuple[float, float, float, float] | None = None


#: A robot entry's keys of its own body: the leader's ``footprint``, a follower's and its ``limits``.
BODY_KEYS = frozenset({"footprint", "limits"})


@dataclass(frozen=True)
class RobotBody:
    """One robot of a team of different robots: its footprint (m, its diameter) and its limits."""

    footprint: float
    limits: ActuatorLimits


#: The ``safety:`` keys of the filter (the others are the timeouts of :mod:`cmas_tools.scenario`).
FILTER_KEYS = frozenset(SafetySpec.__dataclass_fields__)
#: ``safety.filter``: false turns the filter off (robots outside cmas have it on by default).
SWITCH = "filter"


@dataclass(frozen=True)
class TeamSpec:
    """``protocol``, the observer (``observer_gain``, 1/s; on with ``protocol: formation``), each
    follower's place (formation) and the safety filter (None: off)."""

    protocol: str = "paper"
    observer: bool = False
    observer_gain: float = 5.0
    places: dict[str, tuple[float, float]] = field(default_factory=dict)
    safety: SafetySpec | None = None
    filter_off: bool = False  # ``safety.filter: false``: no filter, not even for robots outside cmas
    limited: bool = False  # the scenario gives finite v_max and omega_max (the filter needs both)
    #: every robot's body by id when a robot's entry gives its own (a team of different robots), else empty
    bodies: dict[str, RobotBody] = field(default_factory=dict)
    footprint: float = DEFAULT_FOOTPRINT  # the team's (``safety.footprint``): min_distance is meant for it

    def safety_for(self, external: bool) -> SafetySpec | None:
        """The filter of a run: the scenario's; with robots outside cmas, Burger defaults unless
        the scenario turns it off (``safety.filter: false``)."""
        if self.safety is not None or not external or self.filter_off or not self.limited:
            return self.safety  # the filter holds the actuator limits: none without them
        return SafetySpec(DEFAULT_MIN_DISTANCE)

    @property
    def formation(self) -> bool:
        return self.protocol == "formation"


def team_spec(top: Fields, scenario: Scenario) -> TeamSpec:
    """The team section of a scenario read so far (``top`` its fields)."""
    protocol = top.text("protocol", "paper", choices=PROTOCOLS)
    observer = top.mapping("observer", {}, allowed={"gain"}) if "observer" in top else None
    gain = observer.number("gain", 5.0, positive=True, maximum=MAX_GAIN, unit="1/s") if observer is not None else 5.0
    safety = _safety(top.mapping("safety", {}), scenario.control_rate, scenario)
    footprint = DEFAULT_FOOTPRINT if safety is None else safety.footprint
    bodies = _bodies(top, scenario, footprint)
    places = _places(top, scenario, protocol, bodies)
    return TeamSpec(
        protocol=protocol,
        observer=protocol == "formation" or observer is not None,
        observer_gain=gain,
        places=places,
        safety=safety,
        filter_off=top.mapping("safety", {}).get("filter", True) is False,
        limited=scenario.v_max is not None and scenario.omega_max is not None,
        bodies=bodies,
        footprint=footprint,
    )


def _bodies(top: Fields, scenario: Scenario, footprint: float) -> dict[str, RobotBody]:
    """Every robot's body when an entry gives its own ``footprint`` or ``limits``, else none."""
    entries = [(top.mapping("leader"), scenario.leader.id)]
    entries += [(entry, f.id) for entry, f in zip(top.mappings("followers"), scenario.followers, strict=True)]
    if not any(BODY_KEYS.intersection(entry.data) for entry, _ in entries):
        return {}
    team_limits = ActuatorLimits(scenario.v_max, scenario.omega_max)
    bodies = {}
    for entry, robot in entries:
        own = footprint
        if "footprint" in entry:
            own = entry.number("footprint", positive=True, maximum=MAX_COORDINATE, unit="m")
        limits = team_limits
        if "limits" in entry:
            if scenario.v_max is None or scenario.omega_max is None:
                entry.fail(
                    "limits", "a robot's own limits need the scenario's limits.v_max and omega_max (the leader's)"
                )
            given = entry.mapping("limits", allowed={"v_max", "omega_max"})
            limits = ActuatorLimits(
                given.number("v_max", scenario.v_max, positive=True, maximum=MAX_SPEED, unit="m/s"),
                given.number("omega_max", scenario.omega_max, positive=True, maximum=MAX_TURN_RATE, unit="rad/s"),
            )
        bodies[robot] = RobotBody(own, limits)
    return bodies


def _places(
    top: Fields, scenario: Scenario, protocol: str, bodies: dict[str, RobotBody]
) -> dict[str, tuple[float, float]]:
    """Each follower's ``place`` (formation: required of every follower; paper: refused)."""
    entries = top.mappings("followers")
    places = {}
    for entry, follower in zip(entries, scenario.followers, strict=True):
        if "place" not in entry:
            if protocol == "formation":
                entry.fail("place", "protocol: formation needs every follower's place [a_x, a_y] (m, leader's frame)")
            continue
        if protocol != "formation":
            entry.fail("place", "a place is for protocol: formation (this scenario's protocol is paper)")
        a_x, a_y = _within(entry, "place", entry.array("place", (2,)))
        places[follower.id] = (a_x, a_y)
    if places:
        _check_places(top, scenario, places, bodies)
    return places


def _check_places(
    top: Fields, scenario: Scenario, places: dict[str, tuple[float, float]], bodies: dict[str, RobotBody]
) -> None:
    """Refuse places the limits (each follower's own) cannot hold on the reference
    (check_formation's 0.9)."""
    series = scenario.trajectory().sample_many(_sample_times(scenario))
    v_range = (float(min(series.v)), float(max(series.v)))
    w_range = (float(min(series.omega)), float(max(series.omega)))
    team_limits = ActuatorLimits(scenario.v_max, scenario.omega_max)
    groups: dict[ActuatorLimits, dict[Hashable, Sequence[float]]] = {}
    for follower, place in places.items():
        limits = bodies[follower].limits if follower in bodies else team_limits
        groups.setdefault(limits, {})[follower] = place
    try:
        for limits, offsets in groups.items():
            check_formation(offsets, v_range, w_range, limits)
    except FormationError as exc:
        top.fail("followers", f"place: {exc}")


def _sample_times(scenario: Scenario) -> list[float]:
    steps = max(2, min(10_000, int(scenario.duration * scenario.control_rate) + 1))
    return [scenario.duration * k / (steps - 1) for k in range(steps)]


def _safety(section: Fields, control_rate: float, scenario: Scenario) -> SafetySpec | None:
    """The filter's ``safety:`` keys (None without ``min_distance``)."""
    if not section.boolean("filter", True):
        return None
    if "min_distance" not in section:
        for key in [k for k in section.data if k in FILTER_KEYS]:  # the first in the file
            section.fail(key, "a safety filter setting needs safety.min_distance (the filter is off without it)")
        return None
    if scenario.v_max is None or scenario.omega_max is None:
        section.fail(
            "min_distance",
            "the safety filter holds the actuator limits itself: give limits.v_max and limits.omega_max",
        )
    d = SafetySpec(0.0)

    def length(key: str, default: Any = MISSING) -> float:
        return section.number(key, default, positive=True, maximum=MAX_COORDINATE, unit="m")

    spec = SafetySpec(
        min_distance=length("min_distance"),
        footprint=length("footprint", d.footprint),
        sensing_range=length("sensing_range", d.sensing_range),
        look_ahead=length("look_ahead", d.look_ahead),
        look_aside=section.number("look_aside", d.look_aside, nonnegative=True, maximum=MAX_COORDINATE, unit="m"),
        barrier_gain=section.number("barrier_gain", d.barrier_gain, positive=True, maximum=1.0 / 0.001, unit="1/s"),
        localization_error=section.number(
            "localization_error", d.localization_error, nonnegative=True, maximum=MAX_COORDINATE, unit="m"
        ),
        deadlock_breaker=section.boolean("deadlock_breaker", d.deadlock_breaker),
        sensing_delay=section.number("sensing_delay", d.sensing_delay, nonnegative=True, maximum=MAX_WAIT, unit="s"),
        sensing_loss=section.number("sensing_loss", d.sensing_loss, minimum=0.0, maximum=0.999),
        sensing_seed=section.integer("sensing_seed", d.sensing_seed, minimum=0, maximum=2**63 - 1),
        obstacles=_obstacles(section),
        arena=_arena(section),
    )
    if spec.sensing_delay:
        period = 1.0 / control_rate
        if abs(round(spec.sensing_delay / period) * period - spec.sensing_delay) > 1e-9:
            section.fail(
                "sensing_delay",
                f"expected a whole number of control periods ({period:g} s), got {spec.sensing_delay:g}",
            )
    if spec.footprint > spec.min_distance:
        section.fail(
            "footprint", f"expected at most min_distance ({spec.min_distance:g} m): robots that far apart would touch"
        )
    return spec


def _within(fields: Fields, key: str, values) -> tuple[float, ...]:
    """``values`` (numbers read at ``key``), each within MAX_COORDINATE m of the origin."""
    for i, value in enumerate(values.ravel()):
        if abs(value) > MAX_COORDINATE:
            fields.fail(
                key, f"expected numbers in {-MAX_COORDINATE:g}..{MAX_COORDINATE:g} m, got {value:g} (entry {i})"
            )
    return tuple(float(v) for v in values.ravel())


def _obstacles(section: Fields) -> tuple[tuple[float, float, float], ...]:
    """``obstacles``: circles [x, y, radius] (m), radius > 0."""
    given = section.get("obstacles", [])
    if not isinstance(given, list):
        section.fail("obstacles", f"expected a list of [x, y, radius], got {given!r}")
    circles = section.array("obstacles", (len(given), 3)) if given else None
    if circles is None:
        return ()
    _within(section, "obstacles", circles)
    for k, (x, y, r) in enumerate(circles):
        if r <= 0:
            section.fail(f"obstacles[{k}]", f"expected [x, y, radius] with radius > 0, got {[x, y, r]}")
    return tuple((float(x), float(y), float(r)) for x, y, r in circles)


def _arena(section: Fields) -> tuple[float, float, float, float] | None:
    """``arena``: [x_min, x_max, y_min, y_max] (m), or None."""
    if section.get("arena", None) is None:
        return None
    x_min, x_max, y_min, y_max = _within(section, "arena", section.array("arena", (4,)))
    if not (x_min < x_max and y_min < y_max):
        section.fail(
            "arena",
            f"expected [x_min, x_max, y_min, y_max], x_min < x_max and y_min < y_max, got {[x_min, x_max, y_min, y_max]}",
        )
    return x_min, x_max, y_min, y_max
