"""The whole team offline: leader, followers and graph simulated without ROS, batched across runs.

What a parameter study runs. It does what a lockstep ``cmas run`` does, with the nodes' own core
modules and nothing else: the simulator's physics (:func:`cmas_sim.kinematics.rk4_step` at the
physics rate, every command held for a control period, saturated by
:class:`cmas_common.actuators.ActuatorLimits`, the odometry noise of ``noise:`` drawn as the
simulator draws it), what a node sees (:mod:`cmas_common.wire`: the time read back from a
nanosecond stamp, the heading from a planar quaternion, unwrapped as
:class:`cmas_common.angles.HeadingUnwrapper` does), the leader's law
(:func:`cmas_leader.controllers.make_controller`, as ``cmas offline`` builds it) and every
follower's decision (:func:`cmas_follower.consensus.follower_decision` on
:class:`~cmas_follower.consensus.FollowerConsensus`: the neighbour timeout, the stop while a
source is missing or stale, the exact speed update).

Two implementations, one arithmetic:

- :func:`simulate_team_reference`: one run, robot by robot and message by message, calling the
  scalar functions the nodes call. It is the baseline of ``benchmarks/bench_team_offline.py``.
- :func:`simulate_team`: a batch of runs at once, every array shaped (runs, robots, ...):
  :meth:`ConvexController.command_batch` / :meth:`KanayamaController.command_batch` for the
  leaders, :class:`cmas_follower.consensus.TeamConsensus` for the followers, one
  :func:`rk4_step` for every robot of every run. Each run of a batch equals
  :func:`simulate_team_reference` of that run alone, bit for bit (tests/tools/test_team_offline.py),
  and the leader equals :func:`cmas_tools.analysis.offline.simulate_tracking` and a clean
  lockstep ``cmas run``'s leader bit for bit.

**Delivery convention.** In a ROS lockstep run, follower i deciding at step k holds whatever
state of each source DDS delivered before its odometry of step k: the state of step k, k - 1 or
even k - 2 (the sender publishes its state after its command, and the simulator may publish the
next odometry before the state has reached the follower). Here a state published at step k is
heard from step k + 1 on: every decision of step k sees its sources' states of step k - 1 (none
at step 0: the followers wait, as they mostly do in a ROS run). Measured on 3 lockstep laps of
the paper scenario (bags of ``cmas run --scenario paper --speed 0``, the state each follower used
told from its command), a ROS follower used the state of step k in 4-23 % of its decisions, of
k - 1 in 72-80 %, of k - 2 in 4-16 % (follower_1 and follower_2, which hear the leader, lag more).

**Spread.** The leader's figures are equal (its series bit for bit). The followers' figures of
``metrics.json`` (:func:`team_figures`) differ from a ROS run's by the delivery order; max abs
difference, offline minus ROS, over the five followers and 3 laps of the paper scenario
(``cmas run --scenario paper --speed 0``, 62.83 s, measured 2026-12-15 on 2 cores, Debian 12):

    final_speed_error 3e-16 m/s      final_heading_error 0.0016 rad   heading_lag 0.0013 rad
    speed_settling_time 0.12 s       heading_settling_time 0.08 s     unhealthy_steps 1
    peak_v 0.051 m/s                 peak_omega 0.024 rad/s           control_energy 0.11
    final_offset 0.032 m             final_distance 0.014 m           peak_abs_speed_error 0

(against heading lags of 0.102 and 0.204 rad and peaks of 1 m/s, 3.3 rad/s). Over 5 runs of
5 s, still in the transient, the spread is larger (final speed error 0.012 m/s, heading lag
0.012 rad, peak_v 0.14 m/s): tests/tools/test_team_offline.py allows three times that. The
one-step lag costs the followers omega_r T = 0.002 rad of extra heading lag per hop on the
paper's circle (0.102 rad where omega_r (L + M)^-1 1 predicts 0.100).

**Impairments** (a scenario's ``network:`` section, or a run's :attr:`RunSpec.network`): the same
models, seeded the same way, as a follower node's inbound layer
(:mod:`cmas_common.impairments`): message m of edge j -> i (the state of step m) takes row m of
the edge's stream, its fates come from :func:`~cmas_common.impairments.fates`, each delivered
copy is released at stamp + delay and applied at the first decision at or after its release
(within ``RELEASE_TOLERANCE``) and after the step it was sent, in release order. The simulation
without ROS cannot tell when a copy reaches a node, so it takes the convention above for that:
a copy released at its own step's decision time (no delay) is applied one step later, and a
delay of d on an edge makes the state held at a decision max(1, ceil(d / T)) control periods
old. :func:`simulate_team_reference` runs the nodes' own ``Inbox`` per follower; the batch works
every run's fates out before the simulation (the network is open loop), equal to it bit for bit,
counts included (:attr:`TeamBatch.network`, the ``Inbox.stats()`` of every edge). Where every
delay exceeds a control period, a state is due two or more decisions after it was sent, long
after DDS delivered it, and the spread is gone: a lockstep ``cmas run`` with delays of 0.03-0.07
s and 20 % loss gave this module's series, figures and edge counts exactly (the slow test of
tests/tools/test_team_offline.py).

**A robot's own impairments** (a scenario's ``odom_delay`` and ``disturbance``, per robot or in
``robot_defaults:``; a run's :attr:`RunSpec.odom_delay` / :attr:`RunSpec.disturbance`), as the
nodes apply them: every agent pushes each odometry pose it reads (through the wire, unwrapped)
into a :class:`cmas_common.delay_line.DelayLine` and decides on, and publishes as its pose and
consensus heading, what that returns (the newest pose stamped at or before t - delay, else the
first); the simulator does :func:`cmas_common.impairments.disturb_command` of every robot's
saturated command (in a run where some robot is disturbed) before RK4. The reference runs the
DelayLine and disturb_command themselves; the batch takes each agent's pose from a ring of the
last steps at the index DelayLine's comparisons give (:func:`_delayed_steps`, tested equal), and
calls disturb_command on (runs, robots) arrays. Against lockstep ``cmas run``s of 3 s with
odometry delays of 0-0.1 s (the leader's 0.05 s) and disturbances on every robot: the leader's
series and figures bit for bit; on a TurtleBot3's limits (paper-limited) the followers' figures
within the 5 s spread above (6 runs, 2026-12-15: at most 0.0091 m/s final speed error, 0.0104
rad heading lag, 0.0053 m final distance). Without limits the spread is larger: the leader's
delayed high-gain start swings its speed from -9 to +5 m/s in 0.3 s, and which of its states a
follower used then moves the follower's final distance by up to 0.2 m (11 runs). An odometry
delay is the impairment with a finite delay margin (:mod:`cmas_follower.delay_margin`): on the
paper's graph with every weight x10 (margin 7 steps) the followers' turn rates over the last 2 s
of 6 s are x0.012 those of 0.5-1 s at 5 steps of delay, x13 at 15 (the ROS path: x0.006, x12).

A scenario's silence faults (``faults: [{silence: ...}]``) are channel windows of its network
(:func:`cmas_common.impairments.silenced`, applied by the batch's schedule and by the nodes'
``Inbox``); its kill faults are refused by :func:`team_model` (a process dies on the ROS path only).

**A switching graph** (a scenario's ``graph_schedule:``, :mod:`cmas_follower.topology`), as the
follower nodes apply it: each follower's :class:`~cmas_follower.topology.FollowerSchedule` is
read back from the parameters ``cmas run`` gives its node (the same weights in the same order,
so the same sums); at each decision, after the states due, the graph in force at the decision's
time (:meth:`~cmas_follower.topology.FollowerSchedule.index` of the odometry stamp) is applied by
:meth:`~cmas_follower.consensus.FollowerConsensus.reweight`, the speed state kept; a follower cut
off from every source holds its speed, turns at 0 and stays healthy. Every follower hears the
union of its sources over the schedule (:attr:`TeamModel.edges`, the edges a ``network:`` is
checked against and impaired on); only the graph in force's sources are required. The reference
reweights each follower's object; the batch holds one :class:`TeamConsensus` per graph and picks
the one in force at each step (the switch times are the scenario's, the same for every run of a
batch). :attr:`TeamBatch.graph_switches` is each node's ``graph_switches`` statistics. Against 4
lockstep runs of 6 s of a switch of follower_3 from follower_1 to follower_2 at 4 s: the leader
and every ``graph_switches`` list exactly, the followers within the 5 s spread above but for
peak_omega (0.110 rad/s; tests/tools/test_team_offline.py states it); one 6 s run of
paper-switching (followers cut off from 4 s): within it.

The leader's figures and the followers' are those of ``cmas run``'s ``metrics.json``
(:func:`team_figures`, through :mod:`cmas_tools.analysis.team_series`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.angles import HeadingUnwrapper
from cmas_common.delay_line import STAMP_SLACK_S, DelayLine
from cmas_common.fields import Fields
from cmas_common.impairments import (
    RELEASE_TOLERANCE,
    ActuatorDisturbance,
    ChannelSpec,
    Inbox,
    NetworkSpec,
    disturb_command,
    draw_stream,
    fates,
    least_neighbour_timeout,
    silenced,
)
from cmas_common.wire import heading_through_quaternion, time_through_stamp
from cmas_follower.consensus import DECISION_STATUSES, FollowerConsensus, TeamConsensus, follower_decision
from cmas_follower.graph import CommunicationGraph
from cmas_follower.topology import FollowerSchedule
from cmas_leader.convex_law import ConvexController
from cmas_leader.kanayama import KanayamaController
from cmas_leader.tracking import ReferenceSample
from cmas_leader.trajectories import Trajectory
from cmas_sim.kinematics import rk4_step
from cmas_sim.rates import whole_ratio
from cmas_tools.analysis.offline import TrackingRun
from cmas_tools.analysis.team_series import (
    AgentSeries,
    LeaderTracking,
    TeamSeries,
    consensus_summary,
    follower_metrics,
    leader_metrics,
    predicted_heading_lags,
)
from cmas_tools.scenario import RobotImpairments, Scenario, control_steps

__all__ = [
    "FIGURE_KEYS",
    "NO_NETWORK",
    "RunSpec",
    "TeamBatch",
    "TeamModel",
    "TeamRun",
    "figures_from_metrics",
    "run_spec_of",
    "simulate_team",
    "simulate_team_batch",
    "simulate_team_reference",
    "team_figures",
    "team_model",
]

#: The keys of ``metrics.json`` that :func:`team_figures` gives (the rest is about the ROS run).
FIGURE_KEYS = ("leader", "followers", "consensus", "duration")

_TWO_PI = 2.0 * math.pi


# -- what a batch shares, what each run varies -------------------------------------------------
@dataclass(frozen=True)
class FollowerSetup:
    """One follower as its node is built: id, initial pose, v_i(0), m_i, {j: a_ij} (file order);
    ``schedule``: its view of a switching graph as its node reads it back from its parameters
    (None: the graph is fixed)."""

    id: str
    pose: tuple[float, float, float]
    initial_speed: float
    leader_weight: float
    neighbours: dict[str, float]
    schedule: FollowerSchedule | None = None

    def consensus(self) -> FollowerConsensus:
        """A fresh protocol object, as the follower node builds it."""
        weights: dict[Hashable, float] = {j: w for j, w in self.neighbours.items()}
        return FollowerConsensus(
            weights, self.leader_weight, self.initial_speed, allow_isolated=self.schedule is not None
        )

    def consensus_of(self, graph: int) -> FollowerConsensus:
        """The protocol object after :meth:`FollowerConsensus.reweight` to graph ``graph`` of the
        schedule (its speed state is the caller's: :class:`TeamConsensus` takes it as an input)."""
        c = self.consensus()
        if self.schedule is not None:
            c.reweight(*self.schedule.weights(graph))
        return c

    def sources(self, leader_id: str) -> list[str]:
        """What its node subscribes to, in that order: its neighbours, the leader, then the
        sources it hears in later graphs of the schedule only."""
        out = list(self.neighbours) + ([leader_id] if self.leader_weight > 0 else [])
        if self.schedule is not None:
            out += [s for s in self.schedule.sources if s not in out]
        return out


@dataclass(frozen=True)
class TeamModel:
    """Everything the runs of a batch share: the team of a scenario, as ``cmas run`` would start it.

    Build one with :func:`team_model`.
    """

    name: str
    leader_id: str
    leader_pose: tuple[float, float, float]
    controller: ConvexController | KanayamaController
    reference: Trajectory
    followers: tuple[FollowerSetup, ...]
    duration: float
    control_rate: float
    physics_rate: float
    limits: ActuatorLimits
    neighbour_timeout: float
    noise: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()  # make_controller's warnings (uncertified gains, clipping allowed)
    network: NetworkSpec | None = None  # the scenario's network: section (None: no impairment)
    #: each robot's own impairments (robot_ids order; empty: none), the scenario's odom_delay
    #: (s) and actuator disturbance
    odom_delay: tuple[float, ...] = ()
    disturbance: tuple[ActuatorDisturbance, ...] = ()

    @property
    def robot_ids(self) -> list[str]:
        return [self.leader_id] + [f.id for f in self.followers]

    @property
    def substeps(self) -> int:
        ratio = whole_ratio(self.physics_rate, self.control_rate)
        assert ratio is not None  # checked by team_model
        return ratio

    @property
    def instants(self) -> int:
        """Control instants of a run: k = 0 .. floor(duration * control_rate)."""
        return control_steps(self.duration, self.control_rate) + 1

    def times(self) -> np.ndarray:
        """The control instants as a node reads them from the odometry's stamps (s)."""
        dt = 1.0 / self.physics_rate
        return np.array([time_through_stamp((k * self.substeps) * dt) for k in range(self.instants)])

    @property
    def edges(self) -> list[tuple[str, str]]:
        """Every state edge (source, follower), follower by follower in the order its node
        subscribes: its neighbours (file order), then the leader; with a switching graph, then the
        sources of later graphs only (the union of the schedule's edges)."""
        return [(s, f.id) for f in self.followers for s in f.sources(self.leader_id)]

    @property
    def switching(self) -> bool:
        """Whether the followers' graph switches (a scenario's ``graph_schedule:``)."""
        return any(f.schedule is not None for f in self.followers)

    def graph_indices(self) -> np.ndarray:
        """(n,) the schedule's graph in force at each control instant, as every follower reads it
        from the decision's time (:meth:`FollowerSchedule.index`; all 0 without a schedule)."""
        schedule = self.followers[0].schedule if self.followers else None
        if schedule is None:
            return np.zeros(self.instants, dtype=np.intp)
        return np.array([schedule.index(t) for t in self.times().tolist()], dtype=np.intp)

    def graph(self) -> CommunicationGraph:
        """The followers' graph from t = 0 (m_i and a_ij as the scenario gives them)."""
        config = {f.id: {"leader_weight": f.leader_weight, "neighbours": dict(f.neighbours)} for f in self.followers}
        return CommunicationGraph.from_config(config, require_leader_path=False)


def team_model(
    scenario: Scenario,
    duration: float | None = None,
    controller: str | None = None,
    gains: str | None = None,
    allow_uncertified: bool = False,
    allow_clipping: bool = False,
) -> TeamModel:
    """The team of ``scenario`` (duration, leader controller and gains as ``cmas offline``'s
    options: None means the scenario's). The gain file is checked as every command checks it
    (:func:`~cmas_leader.controllers.make_controller`); its warnings are the model's ``notes``.
    A ``graph_schedule:`` gives each follower its :class:`FollowerSchedule` as its node reads it
    (through its ROS parameters: the same weights, in the same order)."""
    duration = scenario.check_duration(duration)
    kills = [f for f in scenario.faults if f.kind == "kill"]
    if kills:  # a process killed and restarted by cmas run --respawn: nothing here to kill
        raise ValueError(
            f"{scenario.path}: faults: the team offline does not simulate a killed agent ({kills[0].describe()}); "
            "run it with cmas run --respawn (a silence fault it does simulate)"
        )
    impairments = [scenario.leader.impairments] + [f.impairments for f in scenario.followers]
    kind = controller or scenario.leader.controller
    reference = scenario.trajectory()
    law, notes = scenario.leader_law(duration, controller, gains, allow_uncertified, allow_clipping)
    if not isinstance(law, (ConvexController, KanayamaController)):
        raise TypeError(f"controller {kind!r}: no batch evaluation (command_batch) for {type(law).__name__}")
    if whole_ratio(scenario.physics_rate, scenario.control_rate) is None:
        raise ValueError(
            f"rates: physics ({scenario.physics_rate} Hz) must be a whole multiple of control ({scenario.control_rate} Hz)"
        )
    followers = tuple(
        FollowerSetup(
            f.id,
            _pose(f.pose),
            float(f.initial_speed),
            float(f.leader_weight),
            dict(f.neighbours),
            _follower_schedule(scenario, f.id),
        )
        for f in scenario.followers
    )
    return TeamModel(
        name=scenario.name,
        leader_id=scenario.leader.id,
        leader_pose=_pose(scenario.leader.pose),
        controller=law,
        reference=reference,
        followers=followers,
        duration=float(duration),
        control_rate=float(scenario.control_rate),
        physics_rate=float(scenario.physics_rate),
        limits=ActuatorLimits(scenario.v_max, scenario.omega_max),
        neighbour_timeout=float(scenario.safety["neighbour_timeout"]),
        noise=dict(scenario.noise),
        notes=tuple(notes),
        network=scenario.network,
        odom_delay=tuple(float(i.odom_delay) for i in impairments),
        disturbance=tuple(i.disturbance for i in impairments),
    )


def _follower_schedule(scenario: Scenario, follower_id: str) -> FollowerSchedule | None:
    """A follower's view of the scenario's graph schedule as its node builds it: from the
    ``graph_schedule.*`` parameters ``cmas run`` gives it (:mod:`cmas_tools.launch.parameters`),
    with its own graph from t = 0 (None: no schedule)."""
    if scenario.graph_schedule is None:
        return None
    f = next(f for f in scenario.followers if f.id == follower_id)
    return FollowerSchedule.from_parameters(
        scenario.graph_schedule.follower(f.id).parameters(),
        {j: float(w) for j, w in f.neighbours.items()},
        float(f.leader_weight),
        scenario.leader.id,
    )


def _graph_switches(model: TeamModel, graphs: np.ndarray, t: np.ndarray) -> dict[str, list[dict]] | None:
    """Each follower's ``graph_switches`` as its node lists them in its statistics, from the
    graph in force at each instant (None without a schedule)."""
    if not model.switching:
        return None
    out: dict[str, list[dict]] = {}
    for f in model.followers:
        assert f.schedule is not None
        changes = np.flatnonzero(graphs[1:] != graphs[:-1]) + 1
        out[f.id] = [
            {
                "graph": int(graphs[k]),
                "at": f.schedule.starts[graphs[k]],
                "applied": float(t[k]),
                "changed": f.schedule.weights(graphs[k]) != f.schedule.weights(graphs[k - 1]),
            }
            for k in changes.tolist()
        ]
    return out


#: A run's network that is no network at all: states taken as they arrive (a scenario without a
#: ``network:`` section), whatever the batch's scenario says.
NO_NETWORK = NetworkSpec()


def _robot_value(key: str, value, name: str):
    """One robot's ``odom_delay`` (s >= 0) or ``disturbance``, checked (ValueError naming ``name``)."""
    if key == "odom_delay":
        return Fields("", "", {name: value}, error=ValueError).number(name, nonnegative=True)
    if isinstance(value, ActuatorDisturbance):
        value = value.as_dict()
    if not isinstance(value, Mapping):
        raise ValueError(
            f"{name}: expected an ActuatorDisturbance or a mapping of {', '.join(ActuatorDisturbance.KEYS)}, got {value!r}"
        )
    return ActuatorDisturbance.from_fields(Fields("", name, value, error=ValueError))


def _pose(pose) -> tuple[float, float, float]:
    x, y, phi = (float(v) for v in pose)
    return x, y, phi


@dataclass(frozen=True)
class RunSpec:
    """What one run of a batch varies (None: the scenario's value).

    ``noise_seed``, ``position_std`` (m), ``heading_std`` (rad): the simulator's odometry noise
    (``noise:``); ``neighbour_timeout`` (s): the followers' (``safety.neighbour_timeout``);
    ``network``: the impairments of the state messages (``network:``,
    :class:`cmas_common.impairments.NetworkSpec`; :data:`NO_NETWORK` for none, as without a
    section, when the scenario has one). A robot's own impairments: ``odom_delay`` (s, the
    agent's :class:`~cmas_common.delay_line.DelayLine`) and ``disturbance`` (an
    :class:`~cmas_common.impairments.ActuatorDisturbance`, the simulator's), each one value for
    every robot or a mapping {robot id: value} (a robot it does not name keeps the scenario's; there
    a disturbance may also be a mapping of its keys, as in the scenario).
    """

    noise_seed: int | None = None
    position_std: float | None = None
    heading_std: float | None = None
    neighbour_timeout: float | None = None
    network: NetworkSpec | None = None
    odom_delay: float | Mapping[str, float] | None = None
    disturbance: ActuatorDisturbance | Mapping[str, ActuatorDisturbance | Mapping[str, float]] | None = None

    def robots_of(self, model: TeamModel, where: str) -> tuple[list[float], list[ActuatorDisturbance]]:
        """Each robot's odometry delay (s) and actuator disturbance (robot_ids order), checked as
        the scenario checks them (ValueError naming ``where`` and the field)."""
        robots = model.robot_ids
        delays = list(model.odom_delay) or [0.0] * len(robots)
        disturbances = list(model.disturbance) or [ActuatorDisturbance()] * len(robots)
        for key, given, values in (
            ("odom_delay", self.odom_delay, delays),
            ("disturbance", self.disturbance, disturbances),
        ):
            if given is None:
                continue
            name = f"{where}.{key}"
            if isinstance(given, Mapping):
                named = Fields("", name, given, allowed=robots, error=ValueError)
                for i, robot in enumerate(robots):
                    if robot in named:
                        values[i] = _robot_value(key, named.get(robot), named.name(robot))
            else:
                values[:] = [_robot_value(key, given, name)] * len(robots)
        return delays, disturbances

    def network_of(self, model: TeamModel, timeout: float, where: str) -> NetworkSpec | None:
        """The run's network (None: ideal), checked as a follower node checks its channels: the
        timeout must exceed each follower's largest delay plus one control period."""
        network = model.network if self.network is None else self.network
        if network is None or network is NO_NETWORK:
            return None
        if not isinstance(network, NetworkSpec):
            raise ValueError(f"{where}.network: expected a NetworkSpec, got {network!r}")
        period = 1.0 / model.control_rate
        for source, target in model.edges:
            delay = network.channel(source, target).max_delay
            least = least_neighbour_timeout(delay, period)
            if timeout <= least:
                raise ValueError(
                    f"{where}.neighbour_timeout: expected more than {least:g} s (the delay of {source} -> {target}, "
                    f"{delay:g} s, plus one control period), got {timeout:g}"
                )
        return network

    def resolved(self, model: TeamModel, where: str) -> tuple[int, float, float, float]:
        """(noise seed, position std, heading std, neighbour timeout), checked (ValueError naming
        ``where`` and the field)."""
        values = Fields(
            "",
            where,
            {
                "noise_seed": model.noise.get("seed", 0) if self.noise_seed is None else self.noise_seed,
                "position_std": model.noise.get("position_std", 0.0)
                if self.position_std is None
                else self.position_std,
                "heading_std": model.noise.get("heading_std", 0.0) if self.heading_std is None else self.heading_std,
                "neighbour_timeout": model.neighbour_timeout
                if self.neighbour_timeout is None
                else self.neighbour_timeout,
            },
            error=ValueError,
        )
        return (
            values.integer("noise_seed", minimum=0),
            values.number("position_std", nonnegative=True),
            values.number("heading_std", nonnegative=True),
            values.number("neighbour_timeout", positive=True),
        )


# -- the result --------------------------------------------------------------------------------
@dataclass(frozen=True)
class TeamBatch:
    """R runs of a team, sampled at the n control instants; robots in ``robots`` order (the leader
    first), as each agent publishes them in its state.

    Attributes
    ----------
    t : (n,) the control instants (s), as the nodes read them.
    pose : (R, robots, n, 3) the pose each agent saw (x, y, unwrapped heading).
    command : (R, robots, n, 2) (v, omega) sent, after saturation (zero while a follower stands still).
    consensus : (R, robots, n, 2) the consensus heading and speed each agent published.
    status : (R, robots, n) int8, a code of :data:`cmas_follower.consensus.DECISION_STATUSES`
        (the leader's always 0).
    reference : (n, 5) the leader's reference x, y, heading, v, omega.
    error : (R, n, 4) the leader's [e_x, e_y, e_s, e_c]; feedback : (R, n, 2) its u_b;
    command_raw : (R, n, 2) its (v, omega) before saturation; zeta_clipped : (R, n).
    network : per run, one dict per edge of :attr:`TeamModel.edges` (``source``, ``target``,
        ``kind``, ``offered``, ``delivered``, ``dropped``, ``duplicated``, ``applied``,
        ``delay_p50``, ``delay_p99``: a follower node's ``Inbox.stats()``); None if no run of the
        batch has a network (an ideal run's entry is then none either).
    graph_switches : {follower: its node's ``graph_switches`` statistics} (``graph``, ``at``,
        ``applied``, ``changed``: the same in every run of a batch); None without a switching graph.
    """

    model: TeamModel
    runs: tuple[RunSpec, ...]
    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    consensus: np.ndarray
    status: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    feedback: np.ndarray
    command_raw: np.ndarray
    zeta_clipped: np.ndarray
    network: tuple[list[dict], ...] | None = None
    graph_switches: dict[str, list[dict]] | None = None

    @property
    def robots(self) -> list[str]:
        return self.model.robot_ids

    @property
    def healthy(self) -> np.ndarray:
        """(R, robots, n) what each agent's state says: True unless it stood still."""
        return self.status == 0

    def __len__(self) -> int:
        return len(self.runs)

    def leader_run(self, r: int = 0) -> TrackingRun:
        """Run ``r``'s leader as :func:`~cmas_tools.analysis.offline.simulate_tracking` gives it."""
        m = self.model
        return TrackingRun(
            controller=m.controller.name,
            t=self.t,
            pose=self.pose[r, 0],
            reference=self.reference[:, :3],
            reference_velocity=self.reference[:, 3:],
            command=self.command[r, 0],
            command_raw=self.command_raw[r],
            error=self.error[r],
            zeta_clipped=self.zeta_clipped[r],
            control_rate=m.control_rate,
            physics_rate=m.physics_rate,
            limits=m.limits,
        )


@dataclass(frozen=True)
class TeamRun:
    """Run ``index`` of a :class:`TeamBatch` (what :func:`simulate_team_batch` returns per scenario)."""

    batch: TeamBatch
    index: int


def figures_from_metrics(metrics: dict) -> dict:
    """The part of a ROS run's ``metrics.json`` that :func:`team_figures` gives offline."""
    return {key: metrics[key] for key in FIGURE_KEYS if key in metrics}


def team_figures(batch: TeamBatch | TeamRun, r: int = 0) -> dict:
    """Run ``r``'s figures as ``cmas run``'s ``metrics.json`` gives them (:data:`FIGURE_KEYS`:
    ``leader``, ``followers``, ``consensus``, ``duration``), by
    :mod:`cmas_tools.analysis.team_series`' functions on the run's series, as a ROS run's. A
    :class:`TeamRun` names its batch and run itself."""
    if isinstance(batch, TeamRun):
        r = batch.index
        batch = batch.batch
    if not 0 <= r < len(batch):
        raise IndexError(f"run {r}: the batch holds runs 0..{len(batch) - 1}")
    m = batch.model
    agents = {
        robot: AgentSeries(
            robot, batch.t, batch.pose[r, i], batch.command[r, i], batch.consensus[r, i], batch.healthy[r, i]
        )
        for i, robot in enumerate(batch.robots)
    }
    tracking = LeaderTracking(
        batch.t,
        batch.reference,
        batch.error[r],
        batch.feedback[r],
        batch.command[r, 0],
        batch.zeta_clipped[r],
        m.controller.name,
    )
    team = TeamSeries(m.leader_id, agents, tracking)
    # as run_metrics.team_metrics does: the lag the graph predicts at the mean omega_r of the second half
    # (none for a switching graph: no one steady lag to predict)
    half = batch.t >= batch.t[0] + 0.5 * (batch.t[-1] - batch.t[0])
    predicted = None if m.switching else predicted_heading_lags(m.graph(), float(np.mean(batch.reference[half, 4])))
    followers = follower_metrics(team, predicted)
    return {
        "leader": leader_metrics(team),
        "followers": followers,
        "consensus": consensus_summary(followers),
        "duration": float(batch.t[-1] - batch.t[0]),
    }


# -- the batch ---------------------------------------------------------------------------------
#: Steps of odometry noise drawn at once per run (the draws are the simulator's, in its order).
_NOISE_BLOCK = 256


def simulate_team(model: TeamModel, runs: int | Sequence[RunSpec] = 1) -> TeamBatch:
    """A batch of runs of ``model``'s team, vectorised across the runs and the robots.

    ``runs``: the :class:`RunSpec` of each run, or a number of runs of the scenario as it is.
    Run r of the result equals ``simulate_team_reference(model, runs[r])`` bit for bit.
    """
    specs = _run_specs(runs)
    resolved = [spec.resolved(model, f"runs[{r}]") for r, spec in enumerate(specs)]
    robots = model.robot_ids
    R, nr, n = len(specs), len(robots), model.instants
    dt_physics, substeps, period = 1.0 / model.physics_rate, model.substeps, 1.0 / model.control_rate
    limits, law = model.limits, model.controller
    t = model.times()
    graphs = model.graph_indices()  # the graph in force at each decision (one for all runs)
    teams = {int(g): _GraphTeam(model, int(g), period) for g in np.unique(graphs).tolist()}
    stamps = np.array([time_through_stamp(v) for v in t.tolist()])
    timeout = np.array([r[3] for r in resolved])[:, None]
    noise = _Noise(resolved, nr)
    index = {robot: i for i, robot in enumerate(robots)}
    edge_source = np.array([index[source] for source, _ in model.edges], dtype=np.intp)  # its row of the robots
    networks = [spec.network_of(model, resolved[r][3], f"runs[{r}]") for r, spec in enumerate(specs)]
    schedule, network_stats = _schedule(model, networks, stamps)
    own = [spec.robots_of(model, f"runs[{r}]") for r, spec in enumerate(specs)]
    odometry = _OdometryDelay(t, [delays for delays, _ in own])
    disturbance = _disturbances([disturbances for _, disturbances in own])
    run_rows = np.arange(R)[:, None]

    poses = np.broadcast_to(
        np.array([model.leader_pose] + [f.pose for f in model.followers], dtype=float), (R, nr, 3)
    ).copy()
    speed = np.broadcast_to(
        np.array([f.initial_speed for f in model.followers], dtype=float), (R, len(model.followers))
    ).copy()
    unwrapped = np.empty((R, nr))
    out = _Recorder(n, R, nr)
    samples = [model.reference.sample(v) for v in t.tolist()]
    for k in range(n):
        seen = poses + noise.at(k)
        wrapped = _heading_through_quaternion(seen[..., 2])
        unwrapped = wrapped if k == 0 else unwrapped + _remainder(wrapped - unwrapped, _TWO_PI)
        seen[..., 2] = unwrapped
        seen = odometry.seen(k, seen)  # what each agent decides on
        # the leader
        sample = samples[k]
        o = law.command_batch(seen[:, 0, :], sample)
        v0, omega0 = limits.saturate(o.v, o.omega)
        out.reference[k] = sample.x, sample.y, sample.phi, sample.v, sample.omega
        out.error[k], out.feedback[k], out.zeta_clipped[k] = o.error, o.u_b, o.zeta_clipped
        out.command_raw[k, :, 0], out.command_raw[k, :, 1] = o.v, o.omega
        # the followers, from what they heard (the states of earlier steps), on the graph in force
        graph = teams[int(graphs[k])]
        team, shape, used, edge_slot = graph.team, (R, *graph.team.weights.shape), graph.edges, graph.slots
        m = schedule[:, used, k]
        held = m >= 0
        mk = np.where(held, m, 0)
        heard = np.zeros(shape, dtype=bool).reshape(R, -1)
        stamp, heading, spd = (np.zeros(shape).reshape(R, -1) for _ in range(3))
        heard[:, edge_slot] = held
        stamp[:, edge_slot] = stamps[mk]
        state = np.where(held[..., None], out.consensus[mk, run_rows, edge_source[used]], 0.0)
        heading[:, edge_slot], spd[:, edge_slot] = state[..., 0], state[..., 1]
        decision = team.decide(
            t[k],
            seen[:, 1:, 2],
            speed,
            heard.reshape(shape),
            stamp.reshape(shape),
            heading.reshape(shape),
            spd.reshape(shape),
            timeout,
        )
        speed = decision.speed
        v, omega = limits.saturate(decision.v, decision.omega)
        out.pose[k] = seen
        out.command[k, :, 0, 0], out.command[k, :, 0, 1] = v0, omega0
        out.command[k, :, 1:, 0], out.command[k, :, 1:, 1] = v, omega
        out.consensus[k, :, :, 0] = seen[..., 2]
        out.consensus[k, :, 0, 1], out.consensus[k, :, 1:, 1] = o.v, decision.v
        out.status[k, :, 1:] = decision.status
        if k + 1 < n:
            v_all, omega_all = limits.saturate(out.command[k, ..., 0], out.command[k, ..., 1])  # the simulator's
            if disturbance is not None:  # what the robots of the disturbed runs do with it
                disturbed, values = disturbance
                v_d, omega_d = disturb_command(v_all, omega_all, **values)
                v_all, omega_all = np.where(disturbed, v_d, v_all), np.where(disturbed, omega_d, omega_all)
            poses = rk4_step(poses.reshape(-1, 3), v_all.reshape(-1), omega_all.reshape(-1), dt_physics, steps=substeps)
            poses = poses.reshape(R, nr, 3)
    return out.batch(model, tuple(specs), t, network_stats, _graph_switches(model, graphs, t))


class _GraphTeam:
    """One graph of the schedule (the fixed graph: graph 0) as the batch applies it: the
    followers' :class:`TeamConsensus` on its weights (each follower's after ``reweight``, in its
    node's order), the edges of :attr:`TeamModel.edges` it uses and the slot each fills
    (follower i, slot s, flattened); the other edges' states are still held, and unused."""

    def __init__(self, model: TeamModel, graph: int, period: float):
        self.team = TeamConsensus({f.id: f.consensus_of(graph) for f in model.followers}, model.leader_id, period)
        team = self.team
        slot_of = {
            (team.ids[i], source): i * team.slots + s
            for i in range(len(team.ids))
            for s, source in enumerate(team.slot_sources[i])
            if source is not None
        }
        used = [e for e, (source, target) in enumerate(model.edges) if (target, source) in slot_of]
        every = used == list(range(len(model.edges)))  # a fixed graph: basic slicing, no copy
        self.edges: slice | np.ndarray = slice(None) if every else np.array(used, dtype=np.intp)
        self.slots = np.array([slot_of[model.edges[e][1], model.edges[e][0]] for e in used], dtype=np.intp)


def run_spec_of(scenario: Scenario) -> RunSpec:
    """What a scenario sets that runs of one batch may differ in: noise, neighbour timeout, network
    (:data:`NO_NETWORK` for a scenario without a section), every robot's odometry delay and
    actuator disturbance."""
    robots = {scenario.leader.id: scenario.leader.impairments} | {f.id: f.impairments for f in scenario.followers}
    return RunSpec(
        noise_seed=int(scenario.noise["seed"]),
        position_std=float(scenario.noise["position_std"]),
        heading_std=float(scenario.noise["heading_std"]),
        neighbour_timeout=float(scenario.safety["neighbour_timeout"]),
        network=scenario.network if scenario.network is not None else NO_NETWORK,
        odom_delay={robot: float(own.odom_delay) for robot, own in robots.items()},
        disturbance={robot: own.disturbance for robot, own in robots.items()},
    )


def _team_key(scenario: Scenario, duration: float) -> str:
    """Equal for scenarios whose runs can share a batch: all but :func:`run_spec_of`'s fields."""
    clean = RobotImpairments()
    return repr(
        (
            dataclasses.replace(scenario.leader, impairments=clean),
            [dataclasses.replace(f, impairments=clean) for f in scenario.followers],
            sorted(scenario.reference.items()),
            scenario.physics_rate,
            scenario.control_rate,
            scenario.v_max,
            scenario.omega_max,
            duration,
            None  # the switching graph, as each follower's node is given it
            if scenario.graph_schedule is None
            else [scenario.graph_schedule.follower(f.id).parameters() for f in scenario.followers],
        )
    )


def simulate_team_batch(
    scenarios: Sequence[Scenario], durations: Sequence[float | None] | None = None
) -> list[TeamRun]:
    """One run of each scenario (of a sweep), the scenarios that differ only in what a
    :class:`RunSpec` holds simulated as one batch; ``durations`` (None: each scenario's).
    Returns the runs in the order of ``scenarios``."""
    durations = list(durations) if durations is not None else [None] * len(scenarios)
    if len(durations) != len(scenarios):
        raise ValueError(f"durations: expected one per scenario ({len(scenarios)}), got {len(durations)}")
    groups: dict[str, list[int]] = {}
    resolved = []
    for i, (scenario, duration) in enumerate(zip(scenarios, durations)):
        resolved.append(scenario.check_duration(duration))
        groups.setdefault(_team_key(scenario, resolved[i]), []).append(i)
    out: list[TeamRun | None] = [None] * len(scenarios)
    for members in groups.values():
        first = scenarios[members[0]]
        batch = simulate_team(team_model(first, resolved[members[0]]), [run_spec_of(scenarios[i]) for i in members])
        for r, i in enumerate(members):
            out[i] = TeamRun(batch, r)
    return [run for run in out if run is not None]


def _run_specs(runs: int | Sequence[RunSpec]) -> list[RunSpec]:
    if isinstance(runs, (int, np.integer)) and not isinstance(runs, bool):
        if runs < 1:
            raise ValueError(f"runs: expected at least one run, got {runs}")
        return [RunSpec()] * int(runs)
    if isinstance(runs, (str, bytes)) or not isinstance(runs, Sequence):
        raise ValueError(f"runs: expected a number of runs or a sequence of RunSpec, got {runs!r}")
    specs = list(runs)
    if not specs:
        raise ValueError("runs: expected at least one run, got none")
    for r, spec in enumerate(specs):
        if not isinstance(spec, RunSpec):
            raise ValueError(f"runs[{r}]: expected a RunSpec, got {spec!r}")
    return specs


def _schedule(
    model: TeamModel, networks: list[NetworkSpec | None], stamps: np.ndarray
) -> tuple[np.ndarray, tuple[list[dict], ...] | None]:
    """(runs, edges, n): the step whose state each edge's receiver holds at each decision (-1:
    none yet), and the edges' statistics.

    The network is open loop: which state a follower holds depends on the messages' fates and
    stamps alone, so it is worked out before the simulation. On an ideal network it is the
    previous step's. Otherwise message m of edge j -> i (the state of step m) gets its fates from
    row m of the edge's stream (:func:`cmas_common.impairments.draw_stream`,
    :func:`~cmas_common.impairments.fates`, the functions a follower's inbound layer calls), each
    delivered copy the release stamp + delay; the copy is applied at the first decision k > m
    whose time t_k has ``release <= t_k + RELEASE_TOLERANCE`` (the inbound layer's
    :class:`~cmas_common.impairments.ReleaseQueue`), the copies applied at one decision in release
    order (ties: message, then original before copy), the last one held.
    """
    edges, n, runs = model.edges, len(stamps), len(networks)
    ideal = np.broadcast_to(np.arange(-1, n - 1, dtype=np.intp), (runs, len(edges), n))
    if all(net is None for net in networks):
        return ideal, None
    schedule = np.array(ideal)
    stats: list[list[dict]] = [[] for _ in range(runs)]
    due_times = stamps + RELEASE_TOLERANCE
    messages = np.arange(n)
    for e, (source, target) in enumerate(edges):
        # the runs whose channel on this edge is the same share one call of fates()
        groups: dict[tuple[int, ChannelSpec], list[int]] = {}
        for r, net in enumerate(networks):
            if net is not None:
                groups.setdefault((net.seed, net.channel(source, target)), []).append(r)
        for (seed, spec), members in groups.items():
            f = fates(spec, draw_stream(seed, source, target, n))
            quiet = silenced(spec.silence, stamps)  # a silence fault: dropped after the draws, as the inbox does
            delivered, duplicated = f.delivered & ~quiet, f.duplicated & ~quiet
            release = np.stack(
                [
                    np.where(delivered, stamps + f.delay, np.inf),
                    np.where(duplicated, stamps + f.copy_delay, np.inf),
                ],
                axis=-1,
            )  # (n, 2): original, copy
            applied_at = np.maximum(np.searchsorted(due_times, release, side="left"), messages[:, None] + 1)
            applied_at = np.where(np.isfinite(release), applied_at, n)
            held = _held(applied_at, release, n)
            delays = f.delay[delivered]
            p50, p99 = (float(v) for v in np.percentile(delays, [50, 99])) if len(delays) else (None, None)
            entry = {
                "source": source,
                "target": target,
                "kind": "state",
                "offered": n,
                "delivered": int(delivered.sum()),
                "dropped": int((~f.delivered & ~quiet).sum()),
                "duplicated": int(duplicated.sum()),
                "silenced": int(quiet.sum()),
                "delay_p50": p50,
                "delay_p99": p99,
                "applied": int((applied_at < n).sum()),
            }
            for r in members:
                schedule[r, e] = held
                stats[r].append(dict(entry))
    for r, net in enumerate(networks):
        if net is None:  # an ideal run beside impaired ones
            stats[r] = []
    return schedule, tuple(stats)


def _held(applied_at: np.ndarray, release: np.ndarray, n: int) -> np.ndarray:
    """(n,) the message held at each decision, from each copy's decision (n: never) and release,
    both (n messages, copies)."""
    order = np.lexsort((release.ravel(), applied_at.ravel()))  # stable: ties stay message, then copy
    at = applied_at.ravel()[order]
    message = (order // release.shape[1]).astype(np.intp)
    last = np.append(at[1:] != at[:-1], True) & (at < n)  # the last copy applied at each decision
    held = np.full(n, -1, dtype=np.intp)
    held[at[last]] = message[last]
    since = np.maximum.accumulate(np.where(held >= 0, np.arange(n), -1))
    return np.where(since >= 0, held[np.maximum(since, 0)], -1)


class _Noise:
    """The simulator's odometry noise of every run, step by step: run r draws from
    ``default_rng(seed_r)`` one ``normal(size=(robots, 3))`` per control step, as the simulator
    does (drawn in blocks of steps: the same numbers), scaled by (std, std, heading std)."""

    def __init__(self, resolved: list[tuple[int, float, float, float]], robots: int):
        self.robots = robots
        self.noisy = [r for r, (_, p, h, _) in enumerate(resolved) if p > 0 or h > 0]
        self.rngs = {r: np.random.default_rng(resolved[r][0]) for r in self.noisy}
        self.scale = {r: np.array([resolved[r][1], resolved[r][1], resolved[r][2]]) for r in self.noisy}
        self.zeros = np.zeros((len(resolved), robots, 3))
        self.block = np.zeros((0,) + self.zeros.shape)  # no step drawn yet
        self.first = 0

    def at(self, k: int) -> np.ndarray:
        if not self.noisy:
            return self.zeros
        if k - self.first >= len(self.block) or k < self.first:
            size = _NOISE_BLOCK
            block = np.zeros((size,) + self.zeros.shape)
            for r in self.noisy:
                block[:, r] = self.rngs[r].normal(size=(size, self.robots, 3)) * self.scale[r]
            self.block, self.first = block, k
        return self.block[k - self.first]


def _delayed_steps(t: np.ndarray, delay: float) -> np.ndarray:
    """(n,) the step whose sample a :class:`~cmas_common.delay_line.DelayLine` of ``delay`` fed
    one sample at every instant ``t`` returns at each step: the newest stamped at or before
    t_k - delay (``STAMP_SLACK_S`` over it counts), else the first; step k itself for no delay.
    The same comparisons on the same floats as DelayLine.push (tests/tools/test_team_offline.py)."""
    steps = np.arange(len(t))
    if delay == 0:
        return steps
    due = t - delay + STAMP_SLACK_S
    return np.minimum(steps, np.maximum(np.searchsorted(t, due, side="right") - 1, 0))


class _OdometryDelay:
    """Every agent's odometry delay line of a batch: at step k agent i of run r decides on the
    pose of step ``table[which[r, i], k]`` (:func:`_delayed_steps` of its delay), kept in a ring of
    the last ``depth`` steps (the largest lag + 1). No delay anywhere: the poses as they are."""

    def __init__(self, t: np.ndarray, delays: list[list[float]]):
        values = np.array(delays, dtype=float)  # (runs, robots)
        self.active = bool((values > 0).any())
        if not self.active:
            return
        unique, which = np.unique(values, return_inverse=True)
        self.which = which.reshape(values.shape)
        self.table = np.stack([_delayed_steps(t, d) for d in unique.tolist()])  # (delays, n)
        self.depth = int((np.arange(len(t)) - self.table).max()) + 1
        self.ring = np.empty((self.depth,) + values.shape + (3,))
        self.rows, self.robots = np.arange(values.shape[0])[:, None], np.arange(values.shape[1])[None, :]

    def seen(self, k: int, pose: np.ndarray) -> np.ndarray:
        """(runs, robots, 3) the poses the agents decide on at step k, given this step's ``pose``."""
        if not self.active:
            return pose
        self.ring[k % self.depth] = pose
        return self.ring[self.table[self.which, k] % self.depth, self.rows, self.robots]


def _disturbances(per_run: list[list[ActuatorDisturbance]]) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """(disturbed (runs, 1), {key: (runs, robots)}): :func:`~cmas_common.impairments.disturb_command`'s
    arguments for every robot of every run, and the runs where some robot is disturbed (the
    simulator applies it to those only); None if none is."""
    values = {key: np.array([[getattr(d, key) for d in run] for run in per_run]) for key in ActuatorDisturbance.KEYS}
    disturbed = np.any([v.any(axis=1) for v in values.values()], axis=0)[:, None]
    return (disturbed, values) if disturbed.any() else None


def _heading_through_quaternion(yaw: np.ndarray) -> np.ndarray:
    """:func:`cmas_common.wire.heading_through_quaternion` elementwise, bit for bit: its
    operations on arrays (a planar quaternion's x = y = 0 terms included), but ``math.atan2`` per
    element, since numpy's vectorised arctan2 differs from libm's by an ulp at 8 % of the angles
    (numpy's sin and cos agree with libm's here; tests/tools/test_team_offline.py checks both)."""
    z, w = np.sin(yaw / 2.0), np.cos(yaw / 2.0)
    num = (2.0 * (w * z + 0.0 * 0.0)).ravel().tolist()
    den = (1.0 - 2.0 * (0.0 * 0.0 + z * z)).ravel().tolist()
    return np.fromiter(map(math.atan2, num, den), dtype=float, count=len(num)).reshape(np.shape(yaw))


def _remainder(x: np.ndarray, y: float) -> np.ndarray:
    """``math.remainder(x, y)`` elementwise for finite x and y > 0, bit for bit: the remainder
    of fmod is exact, and so is the step of one y back into [-y/2, y/2] (Sterbenz); a tie
    (|r| = y/2 exactly, the even quotient decides) goes to math.remainder itself."""
    r = np.fmod(x, y)
    half = 0.5 * y
    r = np.where(np.abs(r) > half, r - np.copysign(y, r), r)
    tie = np.abs(r) == half
    if tie.any():
        r[tie] = [math.remainder(v, y) for v in np.asarray(x)[tie].tolist()]
    return r


# -- the scalar reference: one run, robot by robot ---------------------------------------------
def simulate_team_reference(model: TeamModel, run: RunSpec | None = None) -> TeamBatch:
    """One run, as the nodes compute it: scalar calls, one robot and one message at a time (a
    batch of one). The baseline the vectorised :func:`simulate_team` is checked and timed against."""
    run = run or RunSpec()
    seed, position_std, heading_std, timeout = run.resolved(model, "runs[0]")
    network = run.network_of(model, timeout, "runs[0]")
    delays, disturbances = run.robots_of(model, "runs[0]")
    odometry = [DelayLine(d) for d in delays]  # AgentNode.odom_delay
    disturbance = {  # SimulatorNode.disturbance: the keys some robot sets, one value per robot
        key: np.array([getattr(d, key) for d in disturbances])
        for key in ActuatorDisturbance.KEYS
        if any(getattr(d, key) for d in disturbances)
    }
    inbox = (
        {
            f.id: Inbox({s: network.channel(s, f.id) for s, t in model.edges if t == f.id}, network.seed, f.id)
            for f in model.followers
        }
        if network is not None
        else None
    )
    robots = model.robot_ids
    n, nr = model.instants, len(robots)
    dt_physics, substeps, period = 1.0 / model.physics_rate, model.substeps, 1.0 / model.control_rate
    limits, law = model.limits, model.controller
    consensus = {f.id: f.consensus() for f in model.followers}
    graph_index = {f.id: 0 for f in model.followers}  # FollowerNode.graph_index
    switches: dict[str, list[dict]] = {f.id: [] for f in model.followers}
    heard: dict[str, dict[Hashable, tuple[float, float, float]]] = {f.id: {} for f in model.followers}
    unwrap = [HeadingUnwrapper() for _ in robots]
    noisy = position_std > 0 or heading_std > 0
    rng = np.random.default_rng(seed)
    poses = np.array([model.leader_pose] + [f.pose for f in model.followers], dtype=float)
    out = _Recorder(n, 1, nr)
    for k in range(n):
        t = time_through_stamp((k * substeps) * dt_physics)
        noise = (
            rng.normal(size=poses.shape) * [position_std, position_std, heading_std] if noisy else np.zeros_like(poses)
        )
        published: dict[str, tuple[float, float, float]] = {}
        commands = np.zeros((nr, 2))
        for i, robot in enumerate(robots):
            x, y, phi = poses[i] + noise[i]
            seen = odometry[i].push(t, np.array([x, y, unwrap[i](heading_through_quaternion(float(phi)))]))
            if i == 0:
                sample = model.reference.sample(t)
                o = law.command(seen, sample)
                v, omega = limits.saturate(o.v, o.omega)
                out.leader(k, 0, sample, o.error, o.u_b, (o.v, o.omega), o.zeta_clipped)
                speed, code = o.v, 0
            else:
                f = model.followers[i - 1]
                if inbox is not None:  # FollowerNode.decide: apply what is due, in release order
                    for source, state in inbox[f.id].due(t):
                        heard[f.id][source] = state
                if f.schedule is not None:  # FollowerNode._switch: the graph in force at t, v_i kept
                    g, before = f.schedule.index(t), graph_index[f.id]
                    if g != before:
                        consensus[f.id].reweight(*f.schedule.weights(g))
                        graph_index[f.id] = g
                        changed = f.schedule.weights(g) != f.schedule.weights(before)
                        switches[f.id].append(
                            {"graph": g, "at": f.schedule.starts[g], "applied": t, "changed": changed}
                        )
                decided_v, decided_omega, status = follower_decision(
                    consensus[f.id], heard[f.id], model.leader_id, t, float(seen[2]), timeout, period
                )
                code = _status_code(status)
                if code == 0:  # it publishes the speed it decided (its v_i), and sends it saturated
                    v, omega = limits.saturate(decided_v, decided_omega)
                    speed = decided_v
                else:  # it stands still and says so (AgentNode._stop)
                    v, omega, speed = 0.0, 0.0, 0.0
            out.agent(k, 0, i, seen, (v, omega), (float(seen[2]), speed), code)
            published[robot] = (time_through_stamp(t), float(seen[2]), speed)
            commands[i] = v, omega
        for source, target in model.edges:  # heard from the next step on (the convention)
            if inbox is None:
                heard[target][source] = published[source]
            else:  # FollowerNode._on_state: offered to the inbound layer
                inbox[target].offer(source, published[source][0], published[source])
        if k + 1 < n:
            v_all, omega_all = limits.saturate(commands[:, 0], commands[:, 1])  # the simulator's
            if disturbance:  # what the robots do with it
                v_all, omega_all = disturb_command(v_all, omega_all, **disturbance)
            poses = rk4_step(poses, v_all, omega_all, dt_physics, steps=substeps)
    stats = (
        None
        if inbox is None
        else ([edge for f in model.followers for edge in _ordered(inbox[f.id].stats(), model, f.id)],)
    )
    return out.batch(model, (run,), model.times(), stats, switches if model.switching else None)


def _ordered(stats: list[dict], model: TeamModel, target: str) -> list[dict]:
    """One follower's inbox statistics in :attr:`TeamModel.edges` order."""
    by_source = {edge["source"]: edge for edge in stats}
    return [by_source[s] for s, t in model.edges if t == target]


def _status_code(status: str) -> int:
    """The code of a :func:`follower_decision` status text."""
    if status == "ok":
        return 0
    for code, name in enumerate(DECISION_STATUSES):
        if code and status.startswith(name):
            return code
    raise ValueError(f"unknown follower status {status!r}")


class _Recorder:
    """The arrays of a batch, filled step by step (time-major, handed out as (R, robots, n, ...))."""

    def __init__(self, n: int, runs: int, robots: int):
        self.pose = np.empty((n, runs, robots, 3))
        self.command = np.empty((n, runs, robots, 2))
        self.consensus = np.empty((n, runs, robots, 2))
        self.status = np.zeros((n, runs, robots), dtype=np.int8)
        self.reference = np.empty((n, 5))
        self.error = np.empty((n, runs, 4))
        self.feedback = np.empty((n, runs, 2))
        self.command_raw = np.empty((n, runs, 2))
        self.zeta_clipped = np.zeros((n, runs), dtype=bool)

    def leader(self, k, r, sample: ReferenceSample, error, u_b, raw, clipped) -> None:
        self.reference[k] = sample.x, sample.y, sample.phi, sample.v, sample.omega
        self.error[k, r], self.feedback[k, r], self.command_raw[k, r], self.zeta_clipped[k, r] = (
            error,
            u_b,
            raw,
            clipped,
        )

    def agent(self, k, r, i, seen, command, consensus, code) -> None:
        self.pose[k, r, i], self.command[k, r, i], self.consensus[k, r, i] = seen, command, consensus
        self.status[k, r, i] = code

    def batch(
        self, model: TeamModel, runs: tuple[RunSpec, ...], t: np.ndarray, network=None, switches=None
    ) -> TeamBatch:
        def runs_first(a: np.ndarray, robots: bool = True) -> np.ndarray:
            return np.moveaxis(a, 0, 2 if robots else 1)

        return TeamBatch(
            model=model,
            runs=runs,
            t=t,
            pose=runs_first(self.pose),
            command=runs_first(self.command),
            consensus=runs_first(self.consensus),
            status=runs_first(self.status),
            reference=self.reference,
            error=runs_first(self.error, False),
            feedback=runs_first(self.feedback, False),
            command_raw=runs_first(self.command_raw, False),
            zeta_clipped=runs_first(self.zeta_clipped, False),
            network=network,
            graph_switches=switches,
        )
