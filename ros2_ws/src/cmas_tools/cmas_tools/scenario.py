"""Mission files: robots, graph, reference, controller, rates, limits, noise, network (ROS-free).

A scenario is a YAML file (see ``scenarios/paper.yaml``, whose comments document every key).
``load_scenario`` validates the whole file before anything is spawned: every problem is a
``ScenarioError`` naming the file and the field, e.g.
``scenarios/x.yaml: followers[2].neighbours: unknown robot 'follower_9'``.

The optional ``network:`` section impairs the graph's state messages (delay, loss, duplication per
edge, seeded; :mod:`cmas_common.impairments`, ``scenarios/paper-lossy.yaml``); without it the
followers take every state as it arrives.

The optional ``graph_schedule:`` section switches the followers' graph at given simulated times
(:mod:`cmas_follower.topology`, ``scenarios/paper-switching.yaml``): every graph valid alone, or,
with ``window``, jointly connected over every window of the mission; each follower subscribes to
every source it hears in some graph (:meth:`Scenario.sources_of`) and applies the graph in force at
each decision. Without it the ``followers`` graph holds for the whole mission.

The optional ``faults:`` section schedules faults, so an experiment is a file
(``scenarios/paper-faults.yaml``, :class:`Fault`): ``{kill: <robot>, at: t}`` (``cmas run``
SIGKILLs the robot's agent process when the simulated clock passes t; with ``--respawn`` it comes
back) and ``{silence: {from: j, to: i}, start: t1, end: t2}`` (the edge's states are dropped in
i's inbound layer during [t1, t2): a ``silence`` window of the edge's channel in the scenario's
network, :mod:`cmas_common.impairments`, which a scenario without a ``network:`` section then gets,
every other edge ideal).

The optional ``external:`` section says how ``cmas run --external-robots`` reaches robots that
are outside cmas (Gazebo, real robots; :class:`ExternalRobot`, docs/real-robots.md): each robot's
namespace and topic names, and where its odometry frame's origin sits in the world frame.
Without it every robot has the defaults: namespace its id, ``odom`` and ``cmd_vel``, its odometry
starting at its scenario ``pose``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cmas_common import agent_parameters
from cmas_common.fields import FieldError, Fields, read_yaml
from cmas_common.impairments import ActuatorDisturbance, NetworkSpec, least_neighbour_timeout
from cmas_common.parameters import default
from cmas_common.resources import ResourceError, resolve_path, share_path
from cmas_follower import follower_parameters
from cmas_follower.graph import CommunicationGraph
from cmas_follower.topology import GraphSchedule
from cmas_leader import leader_parameters
from cmas_leader.controllers import CONTROLLERS, make_controller
from cmas_leader.tracking import TrackingController
from cmas_leader.trajectories import reference_from_config
from cmas_sim import sim_parameters
from cmas_sim.rates import default_clock_rate, whole_ratio


class ScenarioError(FieldError):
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
    impairments: RobotImpairments = field(default_factory=lambda: RobotImpairments())


@dataclass(frozen=True)
class FollowerSpec:
    id: str
    pose: tuple[float, float, float]
    initial_speed: float
    leader_weight: float  # m_i
    neighbours: dict[str, float]  # follower id -> a_ij (i hears j)
    impairments: RobotImpairments = field(default_factory=lambda: RobotImpairments())


@dataclass(frozen=True)
class RobotImpairments:
    """What is wrong with one robot: its odometry reaches its controller ``odom_delay`` s late
    (simulated; :class:`cmas_common.delay_line.DelayLine`), and its actuators are disturbed
    (:class:`cmas_common.impairments.ActuatorDisturbance`, applied by the simulator). Set for every
    robot in ``robot_defaults:``, per robot by the same keys in its entry (which win)."""

    odom_delay: float = 0.0
    disturbance: ActuatorDisturbance = field(default_factory=ActuatorDisturbance)


@dataclass(frozen=True)
class Fault:
    """One scheduled fault of a scenario's ``faults:`` (simulated s): ``kill`` the agent process of
    ``robot`` at ``at``, or ``silence`` the edge ``source`` -> ``target`` during [``start``, ``end``)."""

    kind: str  # "kill" or "silence"
    robot: str = ""
    at: float = 0.0
    source: str = ""
    target: str = ""
    start: float = 0.0
    end: float = 0.0

    def describe(self) -> str:
        if self.kind == "kill":
            return f"kill {self.robot} at {self.at:g} s"
        return f"silence {self.source} -> {self.target} from {self.start:g} s to {self.end:g} s"


@dataclass(frozen=True)
class ExternalRobot:
    """How an agent reaches one robot outside cmas (``external.robots.<id>``): the robot's
    ``namespace`` (default: its id), its odometry and command topics in it (``odom``, ``cmd_vel``,
    as a TurtleBot3 or a Gazebo diff-drive names them; an absolute name is used as it is), and
    ``odom_origin``, the pose (x, y, yaw) of its odometry frame ``<robot>/odom`` in the world frame:
    its scenario pose by default (a real robot's odometry starts at zero where it stands), [0, 0, 0]
    for odometry already in the world frame."""

    namespace: str
    odom: str
    cmd_vel: str
    odom_origin: tuple[float, float, float]

    def _absolute(self, name: str) -> str:
        return name if name.startswith("/") else f"/{self.namespace}/{name}"

    @property
    def odom_topic(self) -> str:
        return self._absolute(self.odom)

    @property
    def cmd_vel_topic(self) -> str:
        return self._absolute(self.cmd_vel)


@dataclass(frozen=True)
class ExternalSpec:
    """The ``external:`` section: ``robots`` by id (every robot of the scenario), ``odom_wait``
    (wall s ``cmas run`` waits for every robot's odometry to flow) and ``odom_loss`` (wall s of
    silence of any robot's odometry that end the run failed)."""

    robots: dict[str, ExternalRobot]
    odom_wait: float = 30.0
    odom_loss: float = 2.0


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
    network: NetworkSpec | None = None  # None: no ``network:`` section, no impairment
    graph_schedule: GraphSchedule | None = None  # None: no ``graph_schedule:``, the followers' graph throughout
    faults: tuple[Fault, ...] = ()  # the ``faults:`` section, in file order
    external: ExternalSpec | None = None  # the ``external:`` section (every robot), filled in by load

    def external_robot(self, robot: str) -> ExternalRobot:
        """How ``cmas run --external-robots`` reaches ``robot`` (the defaults without a section)."""
        if self.external is not None:
            return self.external.robots[robot]
        return _default_external(self, robot)

    @property
    def graph_edges(self) -> list[tuple[str, str]]:
        """Every edge j -> i of the state messages: the leader's to the followers that hear it,
        then each follower's neighbours', in file order; with a graph schedule, then every other
        edge of its graphs (the union: the edges some graph uses)."""
        edges = []
        for f in self.followers:
            if f.leader_weight > 0:
                edges.append((self.leader.id, f.id))
            edges += [(j, f.id) for j in f.neighbours]
        if self.graph_schedule is not None:
            edges += [(str(j), str(i)) for j, i in self.graph_schedule.edges() if (j, i) not in edges]
        return edges

    def sources_of(self, follower_id: str) -> list[str]:
        """The robots a follower hears, in the order its node subscribes (neighbours, then the
        leader; with a graph schedule, then those it hears in later graphs only)."""
        f = next(f for f in self.followers if f.id == follower_id)
        sources = list(f.neighbours) + ([self.leader.id] if f.leader_weight > 0 else [])
        if self.graph_schedule is not None:
            sources += [str(s) for s in self.graph_schedule.sources_of(follower_id) if s not in sources]
        return sources

    @property
    def robot_ids(self) -> list[str]:
        return [self.leader.id] + [f.id for f in self.followers]

    @property
    def initial_poses(self) -> list[tuple[float, float, float]]:
        return [self.leader.pose] + [f.pose for f in self.followers]

    def check_duration(self, duration: float | None, name: str = "--duration") -> float:
        """``duration`` (None: the scenario's), refused (``ScenarioError`` naming ``name``) unless it
        holds at least one control step of ``rates.control``."""
        if duration is None:
            return self.duration
        if duration > MAX_DURATION:
            raise ScenarioError(f"{name}: expected at most {MAX_DURATION:g} s (one day), got {duration:g}")
        if control_steps(duration, self.control_rate) < 1:
            raise ScenarioError(
                f"{name}: expected at least one control period ({1.0 / self.control_rate:g} s at "
                f"rates.control {self.control_rate:g} Hz of {self.path.name}), got {duration:g}"
            )
        schedule = self.graph_schedule
        if schedule is not None and schedule.window is not None and duration > self.duration:
            try:  # the joint check covered the scenario's mission; the last graphs now last longer
                schedule.check_joint(duration)
            except ValueError as exc:
                raise ScenarioError(
                    f"{name}: {duration:g} s is longer than the mission of {self.path.name} ({self.duration:g} s), "
                    f"and over it {exc}"
                ) from None
        return duration

    def follower_index(self, follower_id: str) -> int:
        """1-based index of a follower (its row of L + M)."""
        return 1 + [f.id for f in self.followers].index(follower_id)

    def trajectory(self):
        """The leader's reference trajectory."""
        return reference_from_config(self.reference)

    def leader_law(
        self,
        duration: float,
        controller: str | None = None,
        gains: str | None = None,
        allow_uncertified: bool = False,
        allow_clipping: bool = False,
    ) -> tuple[TrackingController, list[str]]:
        """The leader's control law as every offline command builds it (``controller``, ``gains``:
        None for the scenario's), its gain file checked against the reference over ``duration``
        (:func:`cmas_leader.controllers.make_controller`); with the warnings to print."""
        return make_controller(
            controller or self.leader.controller,
            gains or (str(self.leader.gains) if self.leader.gains else None),
            allow_uncertified or self.leader.allow_uncertified,
            self.leader.kanayama,
            reference=self.trajectory(),
            duration=duration,
            allow_clipping=allow_clipping,
        )

    def graph(self) -> CommunicationGraph:
        """The follower communication graph (from t = 0 with a graph schedule), checked: every
        follower reachable from the leader, unless a schedule with a ``window`` checks it jointly."""
        joint = self.graph_schedule is not None and self.graph_schedule.window is not None
        return CommunicationGraph.from_config(self._graph_config(), require_leader_path=not joint)

    def _graph_config(self) -> dict[Any, dict[str, Any]]:
        return {f.id: {"leader_weight": f.leader_weight, "neighbours": dict(f.neighbours)} for f in self.followers}


_TOP_KEYS = {
    "name",
    "duration",
    "world_frame",
    "rates",
    "reference",
    "leader",
    "followers",
    "limits",
    "noise",
    "safety",
    "network",
    "robot_defaults",
    "graph_schedule",
    "faults",
    "external",
}
_IMPAIRMENT_KEYS = {"odom_delay", "disturbance"}
# the nodes' defaults, from their parameter tables
_AGENT, _FOLLOWER, _SIM = agent_parameters.PARAMETERS, follower_parameters.PARAMETERS, sim_parameters.PARAMETERS
_SAFETY_DEFAULTS = {
    "odom_timeout": default(_AGENT, "odom_timeout"),
    "neighbour_timeout": default(_FOLLOWER, "neighbour_timeout"),
    "cmd_timeout": default(_SIM, "cmd_timeout"),
    "command_wait": default(_SIM, "command_wait"),
}
_NOISE_DEFAULTS = {k: default(_SIM, f"noise_{k}") for k in ("position_std", "heading_std", "seed")}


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


def _robot_id(fields: Fields, key: str) -> str:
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


def _scenario_name(fields: Fields, stem: str) -> str:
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


def control_steps(duration: float, control_rate: float) -> int:
    """The control steps a mission of ``duration`` s has at ``control_rate`` Hz."""
    return int(duration * control_rate + 1e-9)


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
        raise ScenarioError(
            f"--scenario: {given!r} is neither a file nor a shipped scenario "
            f"(shipped: {', '.join(shipped_scenarios())})"
        )
    return path.resolve()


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
#: odometry noise: 100 m and pi rad of standard deviation.
MAX_SPEED = 100.0  # m/s
MAX_TURN_RATE = 100.0  # rad/s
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
#: At most this many samples of the reference are checked against MAX_SPEED and MAX_TURN_RATE.
_REFERENCE_SAMPLES = 100_000

#: A tf2 frame id: names of letters, digits and ``_`` joined by ``/``, no leading ``/`` (tf2
#: refuses one), as REP 105's ``odom``, ``map``, ``robot_1/base_link``.
_FRAME_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def _frame_id(fields: Fields, key: str, default: str) -> str:
    """A frame id field (see :data:`_FRAME_ID`)."""
    frame = fields.text(key, default)
    if not _FRAME_ID.fullmatch(frame):
        fields.fail(
            key, f"expected a tf2 frame id (letters, digits, _ and / between names, no leading /), got {frame!r}"
        )
    return frame


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped scenario's name, see :func:`scenario_path`);
    raise ``ScenarioError`` naming the file and field."""
    try:
        path = scenario_path(str(path))
    except ResourceError as exc:
        raise ScenarioError(f"--scenario: {exc}") from None
    return scenario_from_dict(read_yaml(path, ScenarioError), path)


def scenario_from_dict(data: Any, path: Path) -> Scenario:
    """Validate a scenario mapping (``path`` names it in errors and anchors relative paths)."""
    path = Path(path)
    source = str(path)
    top = Fields(
        source,
        "",
        data,
        allowed=_TOP_KEYS,
        required={"duration", "reference", "leader", "followers"},
        error=ScenarioError,
        limit=MAX_MAGNITUDE,
    )

    rates = top.mapping("rates", {}, allowed={"physics", "control", "clock"})
    # a typo (200e3 for 200) would only show as a run that never ends
    physics_rate = rates.number(
        "physics", default(_SIM, "physics_rate"), positive=True, maximum=MAX_PHYSICS_RATE, unit="Hz"
    )
    control_rate = rates.number(
        "control", default(_AGENT, "control_rate"), positive=True, maximum=MAX_CONTROL_RATE, unit="Hz"
    )
    clock_rate = rates.number(
        "clock", default_clock_rate(control_rate), positive=True, maximum=MAX_CONTROL_RATE, unit="Hz"
    )
    if whole_ratio(physics_rate, control_rate) is None:
        rates.fail("physics", f"expected a whole multiple of rates.control ({control_rate:g} Hz), got {physics_rate:g}")
    if whole_ratio(control_rate, clock_rate) is None:
        rates.fail(
            "clock",
            f"expected rates.control ({control_rate:g} Hz) divided by a whole number "
            f"(/clock goes out with every k-th odometry), got {clock_rate:g}",
        )

    defaults = _robot_impairments(top.mapping("robot_defaults", {}, allowed=_IMPAIRMENT_KEYS), RobotImpairments())
    leader_keys = {"id", "pose", "controller", "gains", "synthesis", "allow_uncertified", "kanayama"} | _IMPAIRMENT_KEYS
    lf = top.mapping("leader", allowed=leader_keys, required={"pose"})
    controller = lf.text("controller", default(leader_parameters.PARAMETERS, "controller"), choices=CONTROLLERS)
    gains = lf.path("gains", None, anchor=path.parent, allow_none=True)
    synthesis = lf.path("synthesis", None, anchor=path.parent, allow_none=True)
    if controller == "convex" and gains is None:
        lf.fail("gains", "the convex controller needs a gain file")
    allow_uncertified = lf.boolean("allow_uncertified", default(leader_parameters.PARAMETERS, "allow_uncertified"))
    kan = lf.mapping("kanayama", {}, allowed={"kx", "ky", "ktheta"})
    kanayama = {k: kan.number(k, positive=True, maximum=MAX_GAIN) for k in ("kx", "ky", "ktheta") if k in kan}
    leader = LeaderSpec(
        _robot_id(lf, "id") if "id" in lf else "leader",
        lf.pose("pose", reach=MAX_COORDINATE, turns=MAX_ANGLE),
        controller,
        gains,
        synthesis,
        allow_uncertified,
        kanayama,
        _robot_impairments(lf, defaults),
    )

    ids = [leader.id]
    followers = []
    follower_fields = top.mappings(
        "followers",
        allowed={"id", "pose", "speed", "leader_weight", "neighbours"} | _IMPAIRMENT_KEYS,
        required={"id", "pose"},
    )
    for ff in follower_fields:
        fid = _robot_id(ff, "id")
        if fid in ids:
            ff.fail("id", f"duplicate robot id {fid!r}")
        ids.append(fid)
        nf = ff.mapping("neighbours", {})
        neighbours = {str(j): nf.number(j, positive=True, maximum=MAX_WEIGHT) for j in nf.data}
        followers.append(
            FollowerSpec(
                fid,
                ff.pose("pose", reach=MAX_COORDINATE, turns=MAX_ANGLE),
                ff.number("speed", 0.0, minimum=-MAX_SPEED, maximum=MAX_SPEED, unit="m/s"),
                ff.number("leader_weight", 0.0, nonnegative=True, maximum=MAX_WEIGHT),
                neighbours,
                _robot_impairments(ff, defaults),
            )
        )
    for ff, f in zip(follower_fields, followers):
        for j in f.neighbours:
            if j == leader.id:
                ff.fail("neighbours", "the leader is heard through leader_weight, not as a neighbour")
            if j not in ids:
                ff.fail("neighbours", f"unknown robot {j!r} (robots: {', '.join(ids)})")
            if j == f.id:
                ff.fail("neighbours", f"{f.id} cannot hear itself")

    limits = top.mapping("limits", {}, allowed={"v_max", "omega_max"})
    noise = top.mapping("noise", {}, allowed=set(_NOISE_DEFAULTS))
    safety = top.mapping("safety", {}, allowed=set(_SAFETY_DEFAULTS))
    reference = _reference_ranges(top.mapping("reference")).data

    scenario = Scenario(
        path=path,
        name=_scenario_name(top, path.stem),
        duration=top.number("duration", positive=True, maximum=MAX_DURATION, unit="s"),
        physics_rate=physics_rate,
        control_rate=control_rate,
        clock_rate=clock_rate,
        world_frame=_frame_id(top, "world_frame", "world"),
        reference=dict(reference),
        leader=leader,
        followers=tuple(followers),
        v_max=limits.number("v_max", None, positive=True, allow_none=True, maximum=MAX_SPEED, unit="m/s"),
        omega_max=limits.number("omega_max", None, positive=True, allow_none=True, maximum=MAX_TURN_RATE, unit="rad/s"),
        noise={
            "position_std": noise.number(
                "position_std", _NOISE_DEFAULTS["position_std"], nonnegative=True, maximum=MAX_POSITION_STD, unit="m"
            ),
            "heading_std": noise.number(
                "heading_std", _NOISE_DEFAULTS["heading_std"], nonnegative=True, maximum=MAX_HEADING_STD, unit="rad"
            ),
            "seed": noise.integer(
                "seed", _NOISE_DEFAULTS["seed"], minimum=0, maximum=2**63 - 1
            ),  # a ROS integer parameter
        },
        safety={k: safety.number(k, d, positive=True, maximum=MAX_WAIT, unit="s") for k, d in _SAFETY_DEFAULTS.items()},
        raw=dict(data),
    )
    if control_steps(scenario.duration, control_rate) < 1:
        top.fail(
            "duration", f"expected at least one control period ({1.0 / control_rate:g} s), got {scenario.duration:g}"
        )
    try:
        trajectory = scenario.trajectory()
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    _check_reference_followable(top, trajectory, scenario.duration, control_rate)
    if "graph_schedule" in top:
        scenario = _with_graph_schedule(scenario, top)
    else:
        try:
            scenario.graph()
        except ValueError as exc:
            raise ScenarioError(f"{path}: followers: {exc}") from None
    if "network" in top:  # after the schedule: its edges are the union's
        scenario = _with_network(scenario, top)
    if "faults" in top:  # after the network: a silence is a window of an edge's channel
        scenario = _with_faults(scenario, top)
    if "external" in top:
        scenario = _with_external(scenario, top)
    return scenario


def _reference_ranges(reference: Fields) -> Fields:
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


def _check_reference_followable(top: Fields, trajectory: Any, duration: float, rate: float) -> None:
    """Refuse a reference whose speed or turn rate, sampled over the mission at ``rate`` (at most
    :data:`_REFERENCE_SAMPLES` times), goes beyond :data:`MAX_SPEED` or :data:`MAX_TURN_RATE` (a
    1 mm circle turns at 200 rad/s at 0.2 m/s)."""
    ts = np.linspace(0.0, duration, min(_REFERENCE_SAMPLES, max(2, control_steps(duration, rate) + 1)))
    series = trajectory.sample_many(ts)
    for values, most, what, unit in (
        (np.abs(series.v), MAX_SPEED, "a speed", "m/s"),
        (np.abs(series.omega), MAX_TURN_RATE, "a turn rate", "rad/s"),
    ):
        beyond = ~(values <= most)  # NaN too
        if np.any(beyond):
            worst = int(np.argmax(beyond))  # the first sample beyond
            top.fail(
                "reference",
                f"expected a path a robot can follow (speed at most {MAX_SPEED:g} m/s, turn rate at most "
                f"{MAX_TURN_RATE:g} rad/s), got {what} of {values[worst]:.3g} {unit} at t = {ts[worst]:g} s",
            )


#: A topic name relative to a namespace, or absolute: ROS name tokens separated by ``/``.
_TOPIC = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def _default_external(scenario: Scenario, robot: str) -> ExternalRobot:
    specs: list[LeaderSpec | FollowerSpec] = [scenario.leader, *scenario.followers]
    pose = next(spec.pose for spec in specs if spec.id == robot)
    return ExternalRobot(robot, "odom", "cmd_vel", pose)


def _with_external(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``external:`` section: ``odom_wait``, ``odom_loss`` and, per robot id
    in ``robots``, ``namespace``, ``odom``, ``cmd_vel`` (ROS names) and ``odom_origin`` (``pose`` or
    [x, y, yaw]); two robots may not share a topic."""
    section = top.mapping("external", allowed=("robots", "odom_wait", "odom_loss"))
    given = section.mapping("robots", {})
    robots = {}
    for robot in given.data:
        if robot not in scenario.robot_ids:
            given.fail(robot, f"unknown robot (robots: {', '.join(scenario.robot_ids)})")
    for robot in scenario.robot_ids:
        entry = given.mapping(robot, {}, allowed=("namespace", "odom", "cmd_vel", "odom_origin"))
        default = _default_external(scenario, robot)
        names = {}
        for key, value in (("namespace", default.namespace), ("odom", default.odom), ("cmd_vel", default.cmd_vel)):
            name = entry.text(key, value)
            if not _TOPIC.fullmatch(name) or (key == "namespace" and name.startswith("/")):
                what = "a namespace" if key == "namespace" else "a topic name (relative to the namespace, or absolute)"
                entry.fail(key, f"expected {what} of letters, digits and underscores, got {name!r}")
            names[key] = name
        origin = default.odom_origin
        if entry.get("odom_origin", "pose") != "pose":
            origin = entry.pose("odom_origin", reach=MAX_COORDINATE, turns=MAX_ANGLE)
        robots[robot] = ExternalRobot(names["namespace"], names["odom"], names["cmd_vel"], origin)
    for key in ("odom_topic", "cmd_vel_topic"):
        seen: dict[str, str] = {}
        for robot, external in robots.items():
            topic = getattr(external, key)
            if topic in seen:
                given.fail(robot, f"{topic} is also {seen[topic]}'s: every robot needs its own topics")
            seen[topic] = robot
    spec = ExternalSpec(
        robots,
        section.number("odom_wait", 30.0, positive=True, maximum=MAX_WAIT, unit="s"),
        section.number("odom_loss", 2.0, positive=True, maximum=MAX_WAIT, unit="s"),
    )
    if spec.odom_loss <= scenario.safety["odom_timeout"]:
        section.fail(
            "odom_loss",
            f"expected more than safety.odom_timeout ({scenario.safety['odom_timeout']:g} s: the agents stop "
            f"the robot first), got {spec.odom_loss:g}",
        )
    return replace(scenario, external=spec)


def _with_faults(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``faults:`` section: each entry a kill (``kill``, ``at``) or a silence
    (``silence: {from, to}``, ``start``, ``end``), checked against the robots, the graph's edges and
    the mission; every silence becomes a window of its edge's channel."""
    faults = []
    edges = scenario.graph_edges
    for entry in top.mappings("faults", []):
        if "kill" in entry:
            entry.expect_keys(("kill", "at"), required=("at",))
            robot = entry.text("kill")
            if robot not in scenario.robot_ids:
                entry.fail("kill", f"unknown robot {robot!r} (robots: {', '.join(scenario.robot_ids)})")
            at = entry.number("at", nonnegative=True, maximum=MAX_DURATION, unit="s")
            if not 0.0 < at < scenario.duration:
                entry.fail("at", f"expected a time inside the mission, 0 < at < {scenario.duration:g} s, got {at:g}")
            faults.append(Fault("kill", robot=robot, at=at))
        elif "silence" in entry:
            entry.expect_keys(("silence", "start", "end"), required=("start", "end"))
            edge = entry.mapping("silence", allowed=("from", "to"), required=("from", "to"))
            source, target = edge.text("from"), edge.text("to")
            for key, robot in (("from", source), ("to", target)):
                if robot not in scenario.robot_ids:
                    edge.fail(key, f"unknown robot {robot!r} (robots: {', '.join(scenario.robot_ids)})")
            if (source, target) not in edges:
                listed = ", ".join(f"{s} -> {t}" for s, t in edges)
                edge.fail("", f"{source} -> {target} is not an edge of the graph (edges: {listed})")
            start = entry.number("start", nonnegative=True, maximum=MAX_DURATION, unit="s")
            end = entry.number("end", nonnegative=True, maximum=MAX_DURATION, unit="s")
            if end <= start:
                entry.fail("end", f"expected end > start ({start:g} s), got {end:g}")
            if start >= scenario.duration:
                entry.fail("start", f"expected a time inside the mission (< {scenario.duration:g} s), got {start:g}")
            faults.append(Fault("silence", source=source, target=target, start=start, end=end))
        else:
            entry.fail(
                "", "expected a fault: {kill: <robot>, at: t} or {silence: {from: j, to: i}, start: t1, end: t2}"
            )
    silences = [f for f in faults if f.kind == "silence"]
    network = scenario.network
    if silences:
        network = network or NetworkSpec(graph_edges=tuple(edges))
        overrides = dict(network.overrides)
        for f in silences:
            channel = overrides.get((f.source, f.target), network.default)
            windows = tuple(sorted((*channel.silence, (f.start, f.end))))
            overrides[(f.source, f.target)] = replace(channel, silence=windows)
        network = replace(network, overrides=overrides)
    return replace(scenario, faults=tuple(faults), network=network)


def _robot_impairments(fields: Fields, defaults: RobotImpairments) -> RobotImpairments:
    """A robot's ``odom_delay`` and ``disturbance`` keys (each absent one: ``defaults``')."""
    odom_delay = fields.number("odom_delay", defaults.odom_delay, nonnegative=True, maximum=MAX_WAIT, unit="s")
    disturbance = defaults.disturbance
    if "disturbance" in fields:
        disturbance = ActuatorDisturbance.from_fields(fields.mapping("disturbance"))
    return RobotImpairments(odom_delay, disturbance)


def _with_graph_schedule(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``graph_schedule:`` section, checked over its mission (the followers'
    graph is the schedule's first, in force from t = 0, and checked with the others)."""
    try:
        initial = CommunicationGraph.from_config(scenario._graph_config(), require_leader_path=False)
    except ValueError as exc:
        raise ScenarioError(f"{scenario.path}: followers: {exc}") from None
    schedule = GraphSchedule.from_fields(
        top.mapping("graph_schedule"),
        initial,
        duration=scenario.duration,
        period=1.0 / scenario.control_rate,
        leader=scenario.leader.id,
    )
    return replace(scenario, graph_schedule=schedule)


def _with_network(scenario: Scenario, top: Fields) -> Scenario:
    """The scenario with its ``network:`` section, checked against the graph and the timeout."""
    network = NetworkSpec.from_fields(top.mapping("network", {}), scenario.graph_edges)
    timeout, period = scenario.safety["neighbour_timeout"], 1.0 / scenario.control_rate
    for source, target in network.graph_edges:
        delay = network.channel(source, target).max_delay
        least = least_neighbour_timeout(delay, period)
        if timeout <= least:
            top.fail(
                "network",
                f"edge {source} -> {target} delays states up to {delay:g} s, and a follower holds a state up to "
                f"one control period ({period:g} s) longer: expected safety.neighbour_timeout above "
                f"{least:g} s, got {timeout:g} s (a follower stops on a state older than the timeout)",
            )
    return replace(scenario, network=network)
