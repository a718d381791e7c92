"""Generated teams: a scenario for N followers with a chosen graph and layout (ROS-free).

The core of ``cmas scenario generate``. From a :class:`TeamSpec` (how many followers, which
graph, which layout, spacing, weights, seed) and a base scenario (whose reference, leader, rates,
limits, noise and safety it keeps; ``paper`` by default) it builds the scenario mapping
(:func:`team_scenario`) and the commented YAML text of it (:func:`scenario_text`), laid out like
``scenarios/paper.yaml``. :func:`generate` does both and checks the text: it must parse back to
the same mapping, validate with :func:`cmas_tools.scenario.scenario_from_dict` (every follower
reachable from the leader, through :mod:`cmas_follower.graph`), and keep the minimum spacing, so a
generated file always loads.

Graphs (``i hears j``: follower i receives j's state; the leader is heard through m_i):

- ``chain``: follower 1 hears the leader, follower k hears follower k-1;
- ``star``: every follower hears the leader;
- ``tree``: binary, by index, with the leader as the root: followers 1 and 2 hear the leader,
  follower k hears follower (k-1)//2 (for five followers, the paper's Fig. 4);
- ``random-tree``: follower k hears one of the leader and followers 1..k-1, uniformly at random
  (numpy's ``default_rng(seed)``);
- ``ring-with-leader``: a directed ring (follower k hears k-1, follower 1 hears follower N) in
  which follower 1 also hears the leader;
- ``k-nearest``: robots ordered by their start's distance from the leader's start (then by index);
  each follower hears the ``nearest`` robots nearest to it among those before it, the leader
  included, so information flows outwards and every follower is reachable.

Layouts, around the leader's start position, every follower with the leader's start heading:

- ``grid``: the square grid of pitch ``spacing`` centred on the leader, filled ring by ring
  (the 8 cells around it, then the 16 around those, ...), each ring counter-clockwise from +x;
- ``circle``: one circle centred on the leader, followers evenly spaced counter-clockwise from
  +x, its radius the smallest (rounded up to the next millimetre, plus one) keeping ``spacing``
  between neighbours and from the leader.

Positions are written rounded to the micrometre; the minimum distance between any two robots
(the leader included) is checked after rounding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cmas_common.fields import load_yaml
from cmas_follower.formation import SHAPES, shape
from cmas_tools.scenario import DRIVE_KEYS, Scenario, scenario_from_dict
from cmas_tools.scenario_fields import MAX_COORDINATE, MAX_WEIGHT

GRAPHS = ("chain", "star", "tree", "random-tree", "ring-with-leader", "k-nearest")
LAYOUTS = ("grid", "circle")

#: More followers than this is a typing error, not a team: a run of 1000 robots is far past what
#: one machine carries today (docs/benchmarks.md), and every check here is O(N^2).
MAX_FOLLOWERS = 1000
#: Decimal places of the written positions (1 um) and of drawn weights.
POSITION_DECIMALS = 6
WEIGHT_DECIMALS = 3
#: Slack of the spacing check for float rounding of exact grid positions (1 nm).
SPACING_TOLERANCE = 1e-9
#: The sender index of the leader in :func:`graph_senders` (followers are 1..N).
LEADER = 0


class GenerateError(ValueError):
    """A team that cannot be generated; ``field`` names the :class:`TeamSpec` field at fault
    (the command line's option is ``--<field>``), ``problem`` says what is wrong."""

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


@dataclass(frozen=True)
class TeamSpec:
    """What to generate. ``weights`` is (low, high): equal for one weight on every edge and
    leader link, otherwise each drawn uniformly in [low, high] (rounded to 3 decimals) after the
    graph, from the same seeded generator. ``nearest`` is k of the ``k-nearest`` graph."""

    followers: int
    graph: str
    seed: int = 0
    layout: str = "grid"
    spacing: float = 1.0
    weights: tuple[float, float] = (1.0, 1.0)
    nearest: int = 2
    name: str = "generated"
    formation: str | None = None  # a shape of cmas_follower.formation.SHAPES: protocol formation
    min_distance: float | None = None  # the safety filter's safety.min_distance (None: the base's)

    def check(self) -> None:
        """Raise :class:`GenerateError` naming the first bad field."""
        n = self.followers
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_FOLLOWERS:
            raise GenerateError("followers", f"expected an integer in 1..{MAX_FOLLOWERS}, got {n!r}")
        if self.graph not in GRAPHS:
            raise GenerateError("graph", f"expected one of {', '.join(GRAPHS)}, got {self.graph!r}")
        if self.layout not in LAYOUTS:
            raise GenerateError("layout", f"expected one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise GenerateError("seed", f"expected an integer >= 0, got {self.seed!r}")
        if not (_finite(self.spacing) and self.spacing > 0):
            raise GenerateError("spacing", f"expected a positive number of metres, got {self.spacing!r}")
        low, high = self.weights
        if not (_finite(low) and _finite(high) and 0 < low <= high <= MAX_WEIGHT):
            raise GenerateError("weight", f"expected 0 < low <= high <= {MAX_WEIGHT:g}, got {low!r}:{high!r}")
        if isinstance(self.nearest, bool) or not isinstance(self.nearest, (int, np.integer)) or self.nearest < 1:
            raise GenerateError("nearest", f"expected an integer >= 1, got {self.nearest!r}")
        if not isinstance(self.name, str) or not self.name.strip():
            raise GenerateError("name", f"expected a non-empty name, got {self.name!r}")
        if self.formation is not None and self.formation not in SHAPES:
            raise GenerateError("formation", f"expected one of {', '.join(SHAPES)}, got {self.formation!r}")
        if self.min_distance is not None and not (_finite(self.min_distance) and self.min_distance > 0):
            raise GenerateError("min-distance", f"expected a positive number of metres, got {self.min_distance!r}")


def _finite(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.number)) and math.isfinite(value)


def follower_ids(n: int) -> list[str]:
    """``follower_1`` ... ``follower_<n>``, as in the shipped scenarios."""
    return [f"follower_{k}" for k in range(1, n + 1)]


# -- layouts ------------------------------------------------------------------------------------
def grid_offsets(n: int) -> np.ndarray:
    """The first ``n`` cells (integer (i, j), the centre left out) of the square grid around the
    centre, ring by ring (max(|i|, |j|) = 1, 2, ...), each ring counter-clockwise from +x."""
    rings = 1
    while (2 * rings + 1) ** 2 - 1 < n:
        rings += 1
    cells = [(i, j) for i in range(-rings, rings + 1) for j in range(-rings, rings + 1) if (i, j) != (0, 0)]
    cells.sort(key=lambda c: (max(abs(c[0]), abs(c[1])), math.atan2(c[1], c[0]) % (2 * math.pi)))
    return np.array(cells[:n], dtype=float).reshape(n, 2)


def circle_radius(n: int, spacing: float) -> float:
    """The circle layout's radius: at least ``spacing`` from the centre and ``spacing`` between
    neighbours (chord 2 r sin(pi/n)), rounded up to the millimetre plus one millimetre, so the
    positions rounded to the micrometre still keep the spacing."""
    needed = spacing if n < 2 else max(spacing, spacing / (2 * math.sin(math.pi / n)))
    return (math.ceil(needed * 1000) + 1) / 1000


def layout_positions(layout: str, n: int, centre: Sequence[float], spacing: float) -> np.ndarray:
    """(n, 2) follower start positions (m) around ``centre`` (the leader's start), rounded to
    :data:`POSITION_DECIMALS`."""
    cx, cy = float(centre[0]), float(centre[1])
    if layout == "grid":
        points = np.array([cx, cy]) + spacing * grid_offsets(n)
    elif layout == "circle":
        radius = circle_radius(n, spacing)
        angles = 2 * np.pi * np.arange(n) / n
        points = np.column_stack([cx + radius * np.cos(angles), cy + radius * np.sin(angles)])
    else:
        raise GenerateError("layout", f"expected one of {', '.join(LAYOUTS)}, got {layout!r}")
    return np.round(points, POSITION_DECIMALS) + 0.0  # + 0.0: no -0.0 in the file


def min_pairwise_distance(points: np.ndarray) -> float:
    """The smallest distance between two of the (k, 2) ``points`` (inf for fewer than two)."""
    points = np.asarray(points, dtype=float)
    best = math.inf
    for i in range(len(points) - 1):
        best = min(best, float(np.min(np.hypot(*(points[i + 1 :] - points[i]).T))))
    return best


# -- graphs -------------------------------------------------------------------------------------
def graph_senders(
    kind: str,
    n: int,
    rng: np.random.Generator | None = None,
    positions: np.ndarray | None = None,
    nearest: int = 2,
) -> list[list[int]]:
    """For each follower k = 1..n (entry k-1), the robots it hears, in order: 0 is the leader
    (:data:`LEADER`), j >= 1 follower j. ``rng`` draws the random tree; ``positions`` ((n+1, 2),
    the leader's first) place the k-nearest graph."""
    followers = range(1, n + 1)
    if kind == "chain":
        return [[k - 1] for k in followers]
    if kind == "star":
        return [[LEADER] for _ in followers]
    if kind == "tree":
        return [[(k - 1) // 2] for k in followers]
    if kind == "random-tree":
        if rng is None:
            raise ValueError("random-tree: a random generator is needed")
        return [[int(rng.integers(0, k))] for k in followers]
    if kind == "ring-with-leader":
        first = [LEADER, n] if n > 1 else [LEADER]  # one follower: its ring is itself, no edge
        return [first] + [[k - 1] for k in followers if k > 1]
    if kind == "k-nearest":
        if positions is None or len(positions) != n + 1:
            raise ValueError(f"k-nearest: expected {n + 1} positions (the leader's first)")
        return _k_nearest(np.asarray(positions, dtype=float), nearest)
    raise GenerateError("graph", f"expected one of {', '.join(GRAPHS)}, got {kind!r}")


def _k_nearest(positions: np.ndarray, k: int) -> list[list[int]]:
    from_leader = np.hypot(*(positions - positions[0]).T)
    order = sorted(range(1, len(positions)), key=lambda r: (from_leader[r], r))
    before = [LEADER]
    senders: dict[int, list[int]] = {}
    for robot in order:
        distance = np.hypot(*(positions[before] - positions[robot]).T)
        ranked = sorted(range(len(before)), key=lambda b: (distance[b], before[b]))
        senders[robot] = sorted(before[b] for b in ranked[:k])
        before.append(robot)
    return [senders[r] for r in range(1, len(positions))]


def graph_words(spec: TeamSpec) -> str:
    """The graph, in one comment line."""
    return {
        "chain": "chain: follower_1 hears the leader, follower_k hears follower_(k-1)",
        "star": "star: every follower hears the leader",
        "tree": "binary tree by index: follower_1 and follower_2 hear the leader, follower_k hears follower_((k-1)//2)",
        "random-tree": f"random tree (seed {spec.seed}): follower_k hears one of the leader and "
        "follower_1..follower_(k-1), drawn uniformly",
        "ring-with-leader": "directed ring: follower_k hears follower_(k-1), follower_1 hears "
        f"follower_{spec.followers} and the leader"
        if spec.followers > 1
        else "ring of one: follower_1 hears the leader",
        "k-nearest": f"{spec.nearest}-nearest: each follower hears its {spec.nearest} nearest robots among "
        "those nearer the leader's start (the leader included)",
    }[spec.graph]


# -- the scenario -------------------------------------------------------------------------------
def _gain_text(base: Scenario, key: str) -> str | None:
    """The base leader's file field as the file wrote it when that is ``package://`` (valid from
    anywhere), else the absolute path it resolved to."""
    raw = base.raw.get("leader", {}).get(key)
    if isinstance(raw, str) and raw.startswith("package://"):
        return raw
    value = getattr(base.leader, key)
    return None if value is None else str(value)


def _section(base: Scenario, name: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """A section of the base scenario, every key given (the base file's own values where it wrote
    them, the validated defaults otherwise)."""
    raw = base.raw.get(name) or {}
    return {key: raw.get(key, value) for key, value in values.items()}


def _weights(spec: TeamSpec, senders: list[list[int]], rng: np.random.Generator) -> list[list[float]]:
    low, high = (float(w) for w in spec.weights)
    if low == high:
        return [[low] * len(s) for s in senders]
    drawn = []
    for s in senders:
        values = np.round(rng.uniform(low, high, size=len(s)), WEIGHT_DECIMALS)
        drawn.append([float(min(max(v, low), high)) for v in values])
    return drawn


def team_scenario(spec: TeamSpec, base: Scenario) -> dict[str, Any]:
    """The scenario mapping of ``spec`` on ``base`` (not yet validated: :func:`generate` does)."""
    spec.check()
    rng = np.random.default_rng(spec.seed)
    leader_x, leader_y, heading = base.leader.pose
    places = shape(spec.formation, spec.followers, spec.spacing) if spec.formation else None
    if places is None:
        positions = layout_positions(spec.layout, spec.followers, (leader_x, leader_y), spec.spacing)
    else:  # every follower starts at its place
        c, s = math.cos(heading), math.sin(heading)
        positions = np.column_stack(
            [leader_x + c * places[:, 0] - s * places[:, 1], leader_y + s * places[:, 0] + c * places[:, 1]]
        ).round(POSITION_DECIMALS)
    senders = graph_senders(spec.graph, spec.followers, rng, np.vstack([[leader_x, leader_y], positions]), spec.nearest)
    weights = _weights(spec, senders, rng)
    ids = follower_ids(spec.followers)

    leader: dict[str, Any] = {
        "id": base.leader.id,
        "pose": list(base.leader.pose),
        "controller": base.leader.controller,
    }
    for key in ("gains", "synthesis"):
        text = _gain_text(base, key)
        if text is not None:
            leader[key] = text
    if base.leader.allow_uncertified:
        leader["allow_uncertified"] = True
    if base.leader.kanayama:
        leader["kanayama"] = dict(base.leader.kanayama)

    followers = []
    for fid, (x, y), heard, w in zip(ids, positions, senders, weights):
        entry: dict[str, Any] = {"id": fid, "pose": [float(x), float(y), heading], "speed": 0.0}
        links = dict(zip(heard, w))
        if LEADER in links:
            entry["leader_weight"] = links.pop(LEADER)
        if links:
            entry["neighbours"] = {ids[j - 1]: weight for j, weight in links.items()}
        followers.append(entry)
    if places is not None:
        for entry, place in zip(followers, places.round(POSITION_DECIMALS).tolist(), strict=True):
            entry["place"] = place

    data = {
        "name": spec.name,
        "duration": base.duration,
        "world_frame": base.world_frame,
        "rates": {"physics": base.physics_rate, "control": base.control_rate, "clock": base.clock_rate},
        "reference": dict(base.reference),
        "leader": leader,
        "followers": followers,
        "limits": {"v_max": base.v_max, "omega_max": base.omega_max, **_drive(base)},
        "noise": _section(base, "noise", base.noise),
        "safety": _section(base, "safety", base.safety) | _filter_section(spec, base),
    }
    if base.simulator != "kinematic":  # what moves the robots, as the base says
        data["simulator"] = base.simulator
        data["mujoco"] = {"friction": base.friction}
    if places is not None:
        data["protocol"] = "formation"
    return data


def _drive(base: Scenario) -> dict[str, float]:
    """The base's drives' accelerations (``limits.v_accel_max``, ``omega_accel_max``) it gives."""
    given = {key: getattr(base.drive, key) for key in DRIVE_KEYS}
    return {key: value for key, value in given.items() if value is not None}


def _filter_section(spec: TeamSpec, base: Scenario) -> dict[str, Any]:
    """The safety filter's keys: ``--min-distance``, else the base's filter (if it has one)."""
    safety = base.team.safety
    if spec.min_distance is not None:
        return {"min_distance": spec.min_distance, **({"footprint": safety.footprint} if safety else {})}
    if safety is None:
        return {}
    values: dict[str, Any] = {
        "min_distance": safety.min_distance,
        "footprint": safety.footprint,
        "sensing_range": safety.sensing_range,
    }
    if safety.obstacles:
        values["obstacles"] = [list(circle) for circle in safety.obstacles]
    return values


# -- the text -----------------------------------------------------------------------------------
_COMMENTS = {
    "duration": "s of simulated time",
    "world_frame": "frame_id of every odometry message and agent state",
    "rates.physics": "Hz: RK4 steps of the simulator",
    "rates.control": "Hz: odometry publication and every controller's rate",
    "reference.center": "m",
    "reference.radius": "m",
    "reference.speed": "m/s (v_r)",
    "reference.direction": "+1 counter-clockwise, -1 clockwise",
    "reference.start_phase": "rad: angle of the start point seen from the centre",
    "leader.pose": "x (m), y (m), heading (rad)",
    "leader.controller": "convex | kanayama",
    "leader.kanayama": "for --controller kanayama: tuned at the convex design's peak input (docs/results.md)",
    "leader.gains": "installed data, or an absolute path",
    "leader.synthesis": "used to synthesize the gains when the file is missing",
    "limits.v_max": "m/s; null = unlimited (the paper's assumption)",
    "limits.omega_max": "rad/s",
    "limits.v_accel_max": "m/s^2: each robot's drive ramps its speed at most this fast",
    "limits.omega_accel_max": "rad/s^2",
    "noise.position_std": "m, Gaussian noise added to published odometry positions",
    "noise.heading_std": "rad, Gaussian noise added to published odometry headings",
    "safety.odom_timeout": "s (wall): an agent without fresh odometry stops (publishes zero cmd_vel)",
    "safety.neighbour_timeout": "s (simulated): a follower whose neighbour state is older stops",
    "safety.cmd_timeout": "s (simulated): the simulator stops a robot whose last cmd_vel is older",
    "safety.command_wait": "s (wall): how long the simulator waits for a control step's commands",
    "safety.min_distance": "m, centre to centre: the safety filter is on (docs/formation.md)",
    "safety.footprint": "m, a robot's diameter: closer centres are a collision",
    "safety.sensing_range": "m, what each robot's range sensor reports",
    "safety.obstacles": "[x, y, radius] m",
}
_COMMENT_COLUMN = 25
_PLAIN = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-./:")


def flow(value: Any, inner: bool = False) -> str:
    """``value`` as one line of YAML flow style (numbers as Python writes them: they read back
    exactly); ``inner``: inside a flow collection, where a plain string may hold no ``:``. A
    string is plain only where YAML 1.1 (``yaml.safe_load``) and cmas's reading
    (:func:`cmas_common.fields.load_yaml`) both read it back as that string."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        allowed = _PLAIN - {":"} if inner else _PLAIN
        plain = (
            set(value) <= allowed
            and not value.startswith("-")
            and yaml.safe_load(value) == value
            and load_yaml(value) == value
        )
        return value if plain else '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{flow(k, True)}: {flow(v, True)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(flow(v, True) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as YAML")


def _line(indent: str, key: str, value: Any, comment: str | None) -> str:
    text = f"{indent}{key}: {flow(value)}"
    if comment:
        text = f"{text:<{_COMMENT_COLUMN - 1}} # {comment}" if len(text) < _COMMENT_COLUMN else f"{text}   # {comment}"
    return text


def _block(data: Mapping[str, Any], name: str, comments: Mapping[str, str] | None = None) -> list[str]:
    lines = [f"{name}:"]
    for key, value in data[name].items():
        comment = (comments or {}).get(key, _COMMENTS.get(f"{name}.{key}"))
        lines.append(_line("  ", key, value, comment))
    return lines


def _clock_comment(rates: Mapping[str, float]) -> str:
    every = round(rates["control"] / rates["clock"])
    suffix = "th" if 10 <= every % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(every % 10, "th")
    nth = "every odometry" if every == 1 else f"every {every}{suffix} odometry"
    return f"Hz: /clock, with {nth} (the nodes take time from message stamps)"


def scenario_text(data: Mapping[str, Any], spec: TeamSpec, base: Scenario, command: str, spacing: float) -> str:
    """The YAML of a :func:`team_scenario` mapping, commented like ``scenarios/paper.yaml``:
    a header saying how it was generated (``command``, the exact command line), the per-key
    comments, one follower per line. ``spacing`` is the measured minimum distance."""
    n = spec.followers
    low, high = spec.weights
    weights = f"every weight {low:g}" if low == high else f"weights drawn uniformly in [{low:g}, {high:g}]"
    if spec.formation:
        layout = f"each at its place, a {spec.formation} of spacing {spec.spacing:g} m (protocol: formation)"
    elif spec.layout == "grid":
        layout = f"a square grid of pitch {spec.spacing:g} m around the leader's start, filled ring by ring"
    else:
        layout = f"a circle of radius {circle_radius(n, spec.spacing):g} m around the leader's start"
    header = [
        f"# A generated team of {n} follower{'s' if n > 1 else ''}: {spec.graph} graph, "
        f"{f'a {spec.formation} formation' if spec.formation else f'{spec.layout} layout'}.",
        "#",
        "# Written by cmas scenario generate (cmas_tools.generate); made again by:",
        f"#   {command}",
        f"#   - base: reference, leader, rates, limits, noise, safety and simulator of {base.name} ({base.path}).",
        f"#   - followers: {layout};",
        f"#     heading {base.leader.pose[2]:.6g} rad (the leader's), initial speed 0. Minimum distance "
        f"between two robots: {spacing:.6g} m (asked: {spec.spacing:g} m).",
        f"#   - graph ({weights}): {graph_words(spec)}.",
        "#     Every follower is reachable from the leader (L + M nonsingular), checked on writing.",
    ]
    lines = [*header]
    lines.append(_line("", "name", data["name"], None))
    if "protocol" in data:
        lines.append(_line("", "protocol", data["protocol"], "followers drive to their places (docs/formation.md)"))
    lines.append(_line("", "duration", data["duration"], _COMMENTS["duration"]))
    lines.append(_line("", "world_frame", data["world_frame"], _COMMENTS["world_frame"]))
    lines += _block(data, "rates", {"clock": _clock_comment(data["rates"])})
    lines += _block(data, "reference")
    lines += _block(data, "leader")
    lines.append("followers:")
    lines += [f"  - {flow(entry)}" for entry in data["followers"]]
    for name in ("limits", "noise", "safety"):
        lines += _block(data, name)
    if "simulator" in data:
        lines.append(_line("", "simulator", data["simulator"], "what moves the robots (the base's)"))
        lines += _block(data, "mujoco")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class GeneratedTeam:
    """What :func:`generate` gives: the checked text, its mapping, the validated scenario and
    the minimum distance between two robots."""

    text: str
    data: dict[str, Any]
    scenario: Scenario
    min_distance: float


def generate(spec: TeamSpec, base: Scenario, command: str, path: str | Path) -> GeneratedTeam:
    """The team of ``spec`` on ``base`` as the text of the file ``path`` (which anchors nothing:
    every path in it is ``package://`` or absolute), checked: it parses back to the mapping,
    validates as a scenario (``ScenarioError`` otherwise; as ``cmas run`` reads it) and keeps
    the spacing."""
    data = team_scenario(spec, base)
    points = np.array([[f["pose"][0], f["pose"][1]] for f in data["followers"]])
    reach = float(np.max(np.abs(points)))
    if reach > MAX_COORDINATE:
        raise GenerateError(
            "spacing",
            f"the {spec.layout} layout of {spec.followers} followers at {spec.spacing:g} m places a robot "
            f"{reach:g} m from the world origin, beyond a scenario's {MAX_COORDINATE:g} m",
        )
    distance = min_pairwise_distance(np.vstack([base.leader.pose[:2], points]))
    # the layouts are built to hold it; a formation's places are rounded to the micrometre
    slack = SPACING_TOLERANCE if spec.formation is None else 2 * 10.0**-POSITION_DECIMALS
    if distance < spec.spacing - slack:
        raise RuntimeError(f"layout {spec.layout}: robots {distance} m apart, below the spacing {spec.spacing} m")
    text = scenario_text(data, spec, base, command, distance)
    parsed = load_yaml(text)
    if parsed != data:
        raise RuntimeError("the generated YAML does not read back as the scenario it was written from")
    scenario = scenario_from_dict(parsed, Path(path))
    return GeneratedTeam(text, data, scenario, distance)
