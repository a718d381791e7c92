"""The team of a scenario as the team offline runs it: what the runs of a batch share
(:class:`TeamModel`, from :func:`team_model`) and what each run may vary (:class:`RunSpec`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.fields import Fields
from cmas_common.impairments import ActuatorDisturbance, NetworkSpec, least_neighbour_timeout
from cmas_common.wire import time_through_stamp
from cmas_follower.consensus import FollowerConsensus
from cmas_follower.graph import CommunicationGraph
from cmas_follower.topology import FollowerSchedule
from cmas_leader.convex_law import ConvexController
from cmas_leader.kanayama import KanayamaController
from cmas_leader.trajectories import Trajectory
from cmas_sim.rates import whole_ratio
from cmas_tools.scenario import RobotImpairments, Scenario, control_steps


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
        config: dict[Hashable, dict[str, Any]] = {
            f.id: {"leader_weight": f.leader_weight, "neighbours": dict(f.neighbours)} for f in self.followers
        }
        return CommunicationGraph.from_config(config, require_leader_path=False)


def _refuse_what_the_batch_does_not_run(scenario: Scenario) -> None:
    """ValueError for a team the batch does not simulate: robots that are not ideal unicycles, a
    killed agent, the formation protocol, the safety filter, the observer, a robot with limits of
    its own."""
    scenario.check_unicycles("the team offline")
    kills = [f for f in scenario.faults if f.kind == "kill"]
    if kills:  # a process killed and restarted by cmas run --respawn: nothing here to kill
        raise ValueError(
            f"{scenario.path}: faults: the team offline does not simulate a killed agent ({kills[0].describe()}); "
            "run it with cmas run --respawn (a silence fault it does simulate)"
        )
    team = scenario.team
    beyond = (
        "protocol formation"
        if team.formation
        else "the safety filter"
        if team.safety
        else "the observer"
        if team.observer
        else ""
    )
    if beyond:  # the batch runs Section 5's protocol alone
        raise ValueError(
            f"{scenario.path}: the team offline batch runs Section 5's protocol without the safety filter, not "
            f"{beyond}; the formation team offline runs it (cmas sweep over a formation scenario, "
            "cmas_tools.analysis.formation_offline)"
        )
    team_limits = ActuatorLimits(scenario.v_max, scenario.omega_max)
    own = [robot for robot, body in team.bodies.items() if body.limits != team_limits]
    if own:  # the batch holds one pair of limits for the whole team
        raise ValueError(
            f"{scenario.path}: limits: the team offline batch holds the scenario's limits for every robot, not "
            f"{', '.join(own)}'s own; a team of different robots runs on the ROS path (cmas run)"
        )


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
    _refuse_what_the_batch_does_not_run(scenario)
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


def team_key(scenario: Scenario, duration: float) -> str:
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


def run_specs(runs: int | Sequence[RunSpec]) -> list[RunSpec]:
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
