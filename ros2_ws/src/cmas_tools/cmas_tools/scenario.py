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

``simulator: mujoco`` moves the robots with physics (TurtleBot3 Burgers in MuJoCo, docs/physics.md;
``cmas run --simulator`` overrides it), and the optional ``mujoco: {friction: f}`` sets the wheels'
sliding friction on the floor there (default 1.0; ice is about 0.02).

``limits:`` may give, beside ``v_max`` and ``omega_max``, the robots' drives' accelerations
``v_accel_max`` (m/s²) and ``omega_accel_max`` (rad/s²): the simulator then ramps what each robot
does towards its command at most that fast, on either backend (:class:`AccelerationLimits`,
``scenarios/paper-burger.yaml``). The controllers do not know of it, and no certificate covers it.

The optional ``external:`` section says how ``cmas run --external-robots`` reaches robots that
are outside cmas (Gazebo, real robots; :class:`ExternalRobot`, docs/real-robots.md): each robot's
namespace and topic names, and where its odometry frame's origin sits in the world frame.
Without it every robot has the defaults: namespace its id, ``odom`` and ``cmd_vel``, its odometry
starting at its scenario ``pose``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cmas_common import agent_parameters
from cmas_common.actuators import AccelerationLimits
from cmas_common.fields import Fields, read_yaml
from cmas_common.impairments import ActuatorDisturbance, NetworkSpec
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
from cmas_sim.backends import SIMULATORS
from cmas_sim.rates import default_clock_rate, whole_ratio
from cmas_tools.scenario_fields import (
    MAX_ACCELERATION,
    MAX_ANGLE,
    MAX_CONTROL_RATE,
    MAX_COORDINATE,
    MAX_DURATION,
    MAX_GAIN,
    MAX_HEADING_STD,
    MAX_MAGNITUDE,
    MAX_PHYSICS_RATE,
    MAX_POSITION_STD,
    MAX_SPEED,
    MAX_TURN_RATE,
    MAX_WAIT,
    MAX_WEIGHT,
    ScenarioError,
    frame_id,
    reference_ranges,
    robot_id,
    scenario_name,
)
from cmas_tools.scenario_sections import (
    ExternalRobot,
    ExternalSpec,
    Fault,
    default_external,
    with_external,
    with_faults,
    with_graph_schedule,
    with_network,
)
from cmas_tools.scenario_team import BODY_KEYS, FILTER_KEYS, SWITCH, TeamSpec, team_spec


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
    team: TeamSpec = field(default_factory=TeamSpec)  # protocol, observer, places, safety filter
    simulator: str = "kinematic"  # what moves the robots (cmas_sim.backends); cmas run --simulator overrides it
    friction: float = 1.0  # simulator mujoco: the wheels' sliding friction on the floor (``mujoco: {friction}``)
    drive: AccelerationLimits = field(default_factory=AccelerationLimits)  # the drives' (limits.*_accel_max)

    @property
    def beyond_unicycles(self) -> str:
        """What moves the robots other than ideal unicycles (the field, for a message), or ``""``."""
        if self.simulator != "kinematic":
            return f"simulator: {self.simulator}"
        return "limits: the drives' accelerations" if self.drive.limited else ""

    def check_unicycles(self, who: str) -> None:
        """ValueError when the robots are more than the ideal unicycles ``who`` moves (an offline path)."""
        if self.beyond_unicycles:
            raise ValueError(
                f"{self.path}: {self.beyond_unicycles}: {who} moves ideal unicycles (RK4, no drive, no physics); "
                "run it with cmas run"
            )

    def external_robot(self, robot: str) -> ExternalRobot:
        """How ``cmas run --external-robots`` reaches ``robot`` (the defaults without a section)."""
        if self.external is not None:
            return self.external.robots[robot]
        return default_external(self, robot)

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
    "simulator",
    "mujoco",
    "protocol",
    "observer",
}
_IMPAIRMENT_KEYS = {"odom_delay", "disturbance"}
#: The drives' accelerations in ``limits:`` (:class:`AccelerationLimits`'s fields) and their units.
DRIVE_KEYS = {"v_accel_max": "m/s^2", "omega_accel_max": "rad/s^2"}
#: the ``mujoco: {friction}`` a typo would not reach (ice is 0.02, rubber on concrete about 1)
MAX_FRICTION = 10.0
# the nodes' defaults, from their parameter tables
_AGENT, _FOLLOWER, _SIM = agent_parameters.PARAMETERS, follower_parameters.PARAMETERS, sim_parameters.PARAMETERS
_SAFETY_DEFAULTS = {
    "odom_timeout": default(_AGENT, "odom_timeout"),
    "neighbour_timeout": default(_FOLLOWER, "neighbour_timeout"),
    "cmd_timeout": default(_SIM, "cmd_timeout"),
    "command_wait": default(_SIM, "command_wait"),
}
_NOISE_DEFAULTS = {k: default(_SIM, f"noise_{k}") for k in ("position_std", "heading_std", "seed")}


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
    top = Fields(
        str(path),
        "",
        data,
        allowed=_TOP_KEYS,
        required={"duration", "reference", "leader", "followers"},
        error=ScenarioError,
        limit=MAX_MAGNITUDE,
    )
    physics_rate, control_rate, clock_rate = _rates(top)
    defaults = _robot_impairments(top.mapping("robot_defaults", {}, allowed=_IMPAIRMENT_KEYS), RobotImpairments())
    leader = _leader(top, path, defaults)
    followers = _followers(top, leader, defaults)
    limits = top.mapping("limits", {}, allowed={"v_max", "omega_max", *DRIVE_KEYS})
    safety = top.mapping("safety", {}, allowed=set(_SAFETY_DEFAULTS) | FILTER_KEYS | {SWITCH})
    reference = reference_ranges(top.mapping("reference")).data
    scenario = Scenario(
        path=path,
        name=scenario_name(top, path.stem),
        duration=top.number("duration", positive=True, maximum=MAX_DURATION, unit="s"),
        physics_rate=physics_rate,
        control_rate=control_rate,
        clock_rate=clock_rate,
        world_frame=frame_id(top, "world_frame", "world"),
        reference=dict(reference),
        leader=leader,
        followers=followers,
        v_max=limits.number("v_max", None, positive=True, allow_none=True, maximum=MAX_SPEED, unit="m/s"),
        omega_max=limits.number("omega_max", None, positive=True, allow_none=True, maximum=MAX_TURN_RATE, unit="rad/s"),
        noise=_noise(top.mapping("noise", {}, allowed=set(_NOISE_DEFAULTS))),
        safety={k: safety.number(k, d, positive=True, maximum=MAX_WAIT, unit="s") for k, d in _SAFETY_DEFAULTS.items()},
        raw=dict(data),
        simulator=top.text("simulator", default(_SIM, "simulator"), choices=SIMULATORS),
        friction=top.mapping("mujoco", {}, allowed={"friction"}).number(
            "friction", default(_SIM, "friction"), positive=True, maximum=MAX_FRICTION
        ),
        drive=AccelerationLimits(
            *(
                limits.number(k, None, positive=True, allow_none=True, maximum=MAX_ACCELERATION, unit=u)
                for k, u in DRIVE_KEYS.items()
            )
        ),
    )
    _check_mission(top, scenario)
    scenario = replace(scenario, team=team_spec(top, scenario))
    return _with_sections(top, scenario)


def _rates(top: Fields) -> tuple[float, float, float]:
    """The ``rates`` section: (physics, control, clock) in Hz, each a whole ratio of the next."""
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
    return physics_rate, control_rate, clock_rate


def _leader(top: Fields, path: Path, defaults: RobotImpairments) -> LeaderSpec:
    """The ``leader`` entry (its gain and synthesis paths anchored at the scenario's folder)."""
    leader_keys = {"id", "pose", "controller", "gains", "synthesis", "allow_uncertified", "kanayama", "footprint"}
    leader_keys |= _IMPAIRMENT_KEYS
    lf = top.mapping("leader", allowed=leader_keys, required={"pose"})
    controller = lf.text("controller", default(leader_parameters.PARAMETERS, "controller"), choices=CONTROLLERS)
    gains = lf.path("gains", None, anchor=path.parent, allow_none=True)
    synthesis = lf.path("synthesis", None, anchor=path.parent, allow_none=True)
    if controller == "convex" and gains is None:
        lf.fail("gains", "the convex controller needs a gain file")
    allow_uncertified = lf.boolean("allow_uncertified", default(leader_parameters.PARAMETERS, "allow_uncertified"))
    kan = lf.mapping("kanayama", {}, allowed={"kx", "ky", "ktheta"})
    kanayama = {k: kan.number(k, positive=True, maximum=MAX_GAIN) for k in ("kx", "ky", "ktheta") if k in kan}
    return LeaderSpec(
        robot_id(lf, "id") if "id" in lf else "leader",
        lf.pose("pose", reach=MAX_COORDINATE, turns=MAX_ANGLE),
        controller,
        gains,
        synthesis,
        allow_uncertified,
        kanayama,
        _robot_impairments(lf, defaults),
    )


def _followers(top: Fields, leader: LeaderSpec, defaults: RobotImpairments) -> tuple[FollowerSpec, ...]:
    """The ``followers`` entries, their ids unique and their neighbours among the other followers."""
    ids = [leader.id]
    followers = []
    follower_fields = top.mappings(
        "followers",
        allowed={"id", "pose", "speed", "leader_weight", "neighbours", "place"} | BODY_KEYS | _IMPAIRMENT_KEYS,
        required={"id", "pose"},
    )
    for ff in follower_fields:
        fid = robot_id(ff, "id")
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
    return tuple(followers)


def _noise(noise: Fields) -> dict[str, float]:
    """The ``noise`` section: the odometry's standard deviations and their seed."""
    return {
        "position_std": noise.number(
            "position_std", _NOISE_DEFAULTS["position_std"], nonnegative=True, maximum=MAX_POSITION_STD, unit="m"
        ),
        "heading_std": noise.number(
            "heading_std", _NOISE_DEFAULTS["heading_std"], nonnegative=True, maximum=MAX_HEADING_STD, unit="rad"
        ),
        "seed": noise.integer("seed", _NOISE_DEFAULTS["seed"], minimum=0, maximum=2**63 - 1),  # a ROS integer parameter
    }


def _check_mission(top: Fields, scenario: Scenario) -> None:
    """At least one control step, and a reference a robot can follow over the mission."""
    if control_steps(scenario.duration, scenario.control_rate) < 1:
        top.fail(
            "duration",
            f"expected at least one control period ({1.0 / scenario.control_rate:g} s), got {scenario.duration:g}",
        )
    try:
        trajectory = scenario.trajectory()
    except ValueError as exc:
        raise ScenarioError(f"{scenario.path}: {exc}") from None
    _check_reference_followable(top, trajectory, scenario.duration, scenario.control_rate)


def _with_sections(top: Fields, scenario: Scenario) -> Scenario:
    """The scenario with its optional sections, in the order they depend on each other."""
    if "graph_schedule" in top:
        scenario = with_graph_schedule(scenario, top)
    else:
        try:
            scenario.graph()
        except ValueError as exc:
            raise ScenarioError(f"{scenario.path}: followers: {exc}") from None
    if "network" in top:  # after the schedule: its edges are the union's
        scenario = with_network(scenario, top)
    if "faults" in top:  # after the network: a silence is a window of an edge's channel
        scenario = with_faults(scenario, top)
    if "external" in top:
        scenario = with_external(scenario, top)
    return scenario


#: At most this many samples of the reference are checked against MAX_SPEED and MAX_TURN_RATE.
_REFERENCE_SAMPLES = 100_000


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


def _robot_impairments(fields: Fields, defaults: RobotImpairments) -> RobotImpairments:
    """A robot's ``odom_delay`` and ``disturbance`` keys (each absent one: ``defaults``')."""
    odom_delay = fields.number("odom_delay", defaults.odom_delay, nonnegative=True, maximum=MAX_WAIT, unit="s")
    disturbance = defaults.disturbance
    if "disturbance" in fields:
        disturbance = ActuatorDisturbance.from_fields(fields.mapping("disturbance"))
    return RobotImpairments(odom_delay, disturbance)
