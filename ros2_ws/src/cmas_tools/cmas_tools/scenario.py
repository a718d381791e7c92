"""Mission files: robots, graph, reference, controller, rates, limits, noise (ROS-free).

A scenario is a YAML file (see ``scenarios/paper.yaml``, whose comments document every key).
``load_scenario`` validates the whole file before anything is spawned: every problem is a
``ScenarioError`` naming the file and the field, e.g.
``scenarios/x.yaml: followers[2].neighbours: unknown robot 'follower_9'``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from cmas_common.resources import ResourceError, resolve_path, share_path

from cmas_sim.rates import default_clock_rate, whole_ratio


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message names the file and the field."""


@dataclass(frozen=True)
class LeaderSpec:
    id: str
    pose: tuple[float, float, float]
    controller: str  # "convex" or "kanayama"
    gains: Path | None  # gain file (convex controller), absolute
    synthesis: Path | None  # synthesis config used when the gain file does not exist yet
    allow_uncertified: bool
    kanayama: dict[str, float]


@dataclass(frozen=True)
class FollowerSpec:
    id: str
    pose: tuple[float, float, float]
    initial_speed: float
    leader_weight: float  # m_i
    neighbours: dict[str, float]  # follower id -> a_ij (i hears j)


@dataclass(frozen=True)
class Scenario:
    """A validated mission. Times in seconds (simulated), rates in Hz, angles in radians."""

    path: Path
    name: str
    duration: float
    physics_rate: float
    control_rate: float
    clock_rate: float
    world_frame: str
    reference: dict[str, Any]
    leader: LeaderSpec
    followers: tuple[FollowerSpec, ...]
    v_max: float | None
    omega_max: float | None
    noise: dict[str, float]
    safety: dict[str, float]
    raw: dict[str, Any] = field(repr=False, compare=False)

    @property
    def robot_ids(self) -> list[str]:
        return [self.leader.id] + [f.id for f in self.followers]

    @property
    def initial_poses(self) -> list[tuple[float, float, float]]:
        return [self.leader.pose] + [f.pose for f in self.followers]

    def follower_index(self, follower_id: str) -> int:
        """1-based index of a follower (its row of L + M)."""
        return 1 + [f.id for f in self.followers].index(follower_id)

    def trajectory(self):
        """The leader's reference trajectory."""
        from cmas_leader.trajectories import reference_from_config

        return reference_from_config(self.reference)

    def graph(self):
        """The follower communication graph (checked: every follower reachable from the leader)."""
        from cmas_follower.graph import CommunicationGraph

        return CommunicationGraph.from_config(
            {f.id: {"leader_weight": f.leader_weight, "neighbours": dict(f.neighbours)} for f in self.followers}
        )


_TOP_KEYS = {"name", "duration", "world_frame", "rates", "reference", "leader", "followers", "limits", "noise", "safety"}
_SAFETY_DEFAULTS = {"odom_timeout": 0.5, "neighbour_timeout": 0.5, "cmd_timeout": 0.25, "command_wait": 2.0}
_NOISE_DEFAULTS = {"position_std": 0.0, "heading_std": 0.0, "seed": 0}


class _Fields:
    """Typed access to one mapping of the file, with errors naming ``file: path.to.field``."""

    def __init__(self, file: Path, where: str, data: Any, allowed: set[str], required: set[str] = frozenset()):
        self.file, self.where = file, where
        if not isinstance(data, Mapping):
            self.fail("", f"expected a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            self.fail(unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(data))
        if missing:
            self.fail(missing[0], "missing")
        self.data = data

    def name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where and key else (self.where or key)

    def fail(self, key: str, problem: str):
        raise ScenarioError(f"{self.file}: {self.name(key)}: {problem}")

    def number(self, key: str, default=None, *, positive=False, nonnegative=False, allow_none=False):
        value = self.data.get(key, default)
        if value is None and allow_none:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(key, f"expected a positive number, got {value!r}")
        if nonnegative and value < 0:
            self.fail(key, f"expected a number >= 0, got {value!r}")
        return float(value)

    def text(self, key: str, default=None, choices=None) -> str:
        value = self.data.get(key, default)
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {value!r}")
        if choices and value not in choices:
            self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def pose(self, key: str) -> tuple[float, float, float]:
        value = self.data.get(key)
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        ):
            self.fail(key, f"expected [x, y, heading] (m, m, rad), got {value!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def path(self, key: str) -> Path | None:
        value = self.data.get(key)
        if value is None:
            return None
        if not isinstance(value, str):
            self.fail(key, f"expected a file path (or package://<package>/<path>), got {value!r}")
        try:
            return resolve_path(value, self.file.parent)
        except ResourceError as exc:
            self.fail(key, str(exc))


#: Names a run's other processes and namespaces take (their logs, statistics files and CPU
#: figures are filed by name), so no robot may be called so.
RESERVED_IDS = ("simulator", "recorder", "viz", "team", "cmas")


def _robot_id(fields: _Fields, key: str) -> str:
    value = fields.text(key)
    if not value.replace("_", "").isalnum() or not value[0].isalpha():
        fields.fail(key, f"expected a ROS name (letters, digits, underscores; starts with a letter), got {value!r}")
    if value in RESERVED_IDS:
        fields.fail(key, f"{value!r} is taken by the run itself (reserved: {', '.join(RESERVED_IDS)}); choose another id")
    return value


#: The scenario ``cmas run`` and ``cmas compare`` use when none is given.
DEFAULT_SCENARIO = "paper"


def shipped_scenarios() -> list[str]:
    """Names of the scenarios installed with cmas_tools (``share/cmas_tools/scenarios``)."""
    return sorted(p.stem for p in share_path("cmas_tools", "scenarios").glob("*.yaml"))


def scenario_path(given: str) -> Path:
    """The file a ``--scenario`` argument names: an existing file, ``package://...``, or the name
    of a shipped scenario (``paper``, ``paper-limited``)."""
    path = Path(given).expanduser()
    if path.exists() or given.startswith("package://"):
        return resolve_path(given)
    if "/" not in given and not given.endswith((".yaml", ".yml")):
        shipped = share_path("cmas_tools", "scenarios", f"{given}.yaml")
        if shipped.exists():
            return shipped
        raise ScenarioError(f"--scenario: {given!r} is neither a file nor a shipped scenario "
                            f"(shipped: {', '.join(shipped_scenarios())})")
    return path.resolve()


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped scenario's name, see :func:`scenario_path`);
    raise ``ScenarioError`` naming the file and field."""
    try:
        path = scenario_path(str(path))
    except ResourceError as exc:
        raise ScenarioError(f"--scenario: {exc}") from None
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
    return scenario_from_dict(data, path)


def scenario_from_dict(data: Any, path: Path) -> Scenario:
    """Validate a scenario mapping (``path`` names it in errors and anchors relative paths)."""
    path = Path(path)
    top = _Fields(path, "", data, _TOP_KEYS, {"duration", "reference", "leader", "followers"})

    rates = _Fields(path, "rates", data.get("rates", {}), {"physics", "control", "clock"})
    physics_rate = rates.number("physics", 200.0, positive=True)
    control_rate = rates.number("control", 50.0, positive=True)
    clock_rate = rates.number("clock", default_clock_rate(control_rate), positive=True)
    if whole_ratio(physics_rate, control_rate) is None:
        rates.fail("physics", f"expected a whole multiple of rates.control ({control_rate:g} Hz), got {physics_rate:g}")
    if whole_ratio(control_rate, clock_rate) is None:
        rates.fail("clock", f"expected rates.control ({control_rate:g} Hz) divided by a whole number "
                            f"(/clock goes out with every k-th odometry), got {clock_rate:g}")

    leader_data = data["leader"]
    lf = _Fields(path, "leader", leader_data, {"id", "pose", "controller", "gains", "synthesis", "allow_uncertified", "kanayama"}, {"pose"})
    controller = lf.text("controller", "convex", choices=("convex", "kanayama"))
    gains, synthesis = lf.path("gains"), lf.path("synthesis")
    if controller == "convex" and gains is None:
        lf.fail("gains", "the convex controller needs a gain file")
    allow_uncertified = leader_data.get("allow_uncertified", False)
    if not isinstance(allow_uncertified, bool):
        lf.fail("allow_uncertified", f"expected true or false, got {allow_uncertified!r}")
    kan = _Fields(path, "leader.kanayama", leader_data.get("kanayama", {}), {"kx", "ky", "ktheta"})
    kanayama = {k: kan.number(k, positive=True) for k in ("kx", "ky", "ktheta") if k in kan.data}
    leader = LeaderSpec(_robot_id(lf, "id") if "id" in leader_data else "leader", lf.pose("pose"), controller,
                        gains, synthesis, allow_uncertified, kanayama)

    followers_data = data["followers"]
    if not isinstance(followers_data, list):
        top.fail("followers", f"expected a list of followers, got {type(followers_data).__name__}")
    ids = [leader.id]
    followers = []
    for k, fd in enumerate(followers_data):
        ff = _Fields(path, f"followers[{k}]", fd, {"id", "pose", "speed", "leader_weight", "neighbours"}, {"id", "pose"})
        fid = _robot_id(ff, "id")
        if fid in ids:
            ff.fail("id", f"duplicate robot id {fid!r}")
        ids.append(fid)
        neighbours_data = fd.get("neighbours", {}) or {}
        nf = _Fields(path, f"followers[{k}].neighbours", neighbours_data, set(neighbours_data))
        neighbours = {str(j): nf.number(j, positive=True) for j in neighbours_data}
        followers.append(FollowerSpec(fid, ff.pose("pose"), ff.number("speed", 0.0),
                                      ff.number("leader_weight", 0.0, nonnegative=True), neighbours))
    for k, f in enumerate(followers):
        for j in f.neighbours:
            if j == leader.id:
                raise ScenarioError(f"{path}: followers[{k}].neighbours: the leader is heard through leader_weight, not as a neighbour")
            if j not in ids:
                raise ScenarioError(f"{path}: followers[{k}].neighbours: unknown robot {j!r} (robots: {', '.join(ids)})")
            if j == f.id:
                raise ScenarioError(f"{path}: followers[{k}].neighbours: {f.id} cannot hear itself")

    limits = _Fields(path, "limits", data.get("limits", {}) or {}, {"v_max", "omega_max"})
    noise = _Fields(path, "noise", data.get("noise", {}) or {}, set(_NOISE_DEFAULTS))
    safety = _Fields(path, "safety", data.get("safety", {}) or {}, set(_SAFETY_DEFAULTS))
    reference = data["reference"]
    if not isinstance(reference, Mapping):
        top.fail("reference", f"expected a mapping, got {type(reference).__name__}")

    scenario = Scenario(
        path=path,
        name=top.text("name", path.stem),
        duration=top.number("duration", positive=True),
        physics_rate=physics_rate,
        control_rate=control_rate,
        clock_rate=clock_rate,
        world_frame=top.text("world_frame", "world"),
        reference=dict(reference),
        leader=leader,
        followers=tuple(followers),
        v_max=limits.number("v_max", None, positive=True, allow_none=True),
        omega_max=limits.number("omega_max", None, positive=True, allow_none=True),
        noise={k: noise.number(k, d, nonnegative=True) for k, d in _NOISE_DEFAULTS.items()},
        safety={k: safety.number(k, d, positive=True) for k, d in _SAFETY_DEFAULTS.items()},
        raw=dict(data),
    )
    try:
        scenario.trajectory()
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    try:
        scenario.graph()
    except ValueError as exc:
        raise ScenarioError(f"{path}: followers: {exc}") from None
    return scenario
