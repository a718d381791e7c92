"""The team offline's lockstep loop: a batch of runs stepped at once, every array shaped (runs,
robots, ...)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cmas_common.impairments import ActuatorDisturbance, disturb_command
from cmas_common.wire import time_through_stamp
from cmas_follower.consensus import TeamConsensus
from cmas_sim.kinematics import rk4_step
from cmas_tools.analysis.team_offline.model import RunSpec, TeamModel, run_spec_of, run_specs, team_key, team_model
from cmas_tools.analysis.team_offline.network import state_schedule
from cmas_tools.analysis.team_offline.odometry import (
    OdometryDelay,
    OdometryNoise,
    headings_through_quaternion,
    remainder,
)
from cmas_tools.analysis.team_offline.results import Recorder, TeamBatch, TeamRun, graph_switches
from cmas_tools.scenario import Scenario

_TWO_PI = 2.0 * math.pi


def simulate_team(model: TeamModel, runs: int | Sequence[RunSpec] = 1) -> TeamBatch:
    """A batch of runs of ``model``'s team, vectorised across the runs and the robots.

    ``runs``: the :class:`RunSpec` of each run, or a number of runs of the scenario as it is.
    Run r of the result equals the scalar reference of that run alone (the nodes' functions
    called robot by robot; tests/tools/team_reference.py) bit for bit.
    """
    specs = run_specs(runs)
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
    noise = OdometryNoise(resolved, nr)
    networks = [spec.network_of(model, resolved[r][3], f"runs[{r}]") for r, spec in enumerate(specs)]
    schedule, network_stats = state_schedule(model, networks, stamps)
    own = [spec.robots_of(model, f"runs[{r}]") for r, spec in enumerate(specs)]
    odometry = OdometryDelay(t, [delays for delays, _ in own])
    disturbance = _disturbances([disturbances for _, disturbances in own])

    poses = np.broadcast_to(
        np.array([model.leader_pose] + [f.pose for f in model.followers], dtype=float), (R, nr, 3)
    ).copy()
    speed = np.broadcast_to(
        np.array([f.initial_speed for f in model.followers], dtype=float), (R, len(model.followers))
    ).copy()
    unwrapped = np.empty((R, nr))
    out = Recorder(n, R, nr)
    samples = [model.reference.sample(v) for v in t.tolist()]
    for k in range(n):
        seen = poses + noise.at(k)
        wrapped = headings_through_quaternion(seen[..., 2])
        unwrapped = wrapped if k == 0 else unwrapped + remainder(wrapped - unwrapped, _TWO_PI)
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
        decision = teams[int(graphs[k])].decide(
            t[k], seen[:, 1:, 2], speed, schedule[:, :, k], stamps, out.consensus, timeout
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
            poses = _physics(poses, out.command[k], model, disturbance, dt_physics, substeps)
    return out.batch(model, tuple(specs), t, network_stats, graph_switches(model, graphs, t))


def _physics(poses, command, model: TeamModel, disturbance, dt_physics: float, substeps: int) -> np.ndarray:
    """(runs, robots, 3) the poses a control period later: the simulator's saturation of each
    ``command`` (runs, robots, 2), the disturbance of the disturbed runs, then RK4."""
    v_all, omega_all = model.limits.saturate(command[..., 0], command[..., 1])  # the simulator's
    if disturbance is not None:  # what the robots of the disturbed runs do with it
        disturbed, values = disturbance
        v_d, omega_d = disturb_command(v_all, omega_all, **values)
        v_all, omega_all = np.where(disturbed, v_d, v_all), np.where(disturbed, omega_d, omega_all)
    moved = rk4_step(poses.reshape(-1, 3), v_all.reshape(-1), omega_all.reshape(-1), dt_physics, steps=substeps)
    return moved.reshape(poses.shape)


class _GraphTeam:
    """One graph of the schedule (the fixed graph: graph 0) as the batch applies it: the
    followers' :class:`TeamConsensus` on its weights (each follower's after ``reweight``, in its
    node's order), the edges of :attr:`TeamModel.edges` it uses, the slot each fills
    (follower i, slot s, flattened) and its source's row of the robots; the other edges' states
    are still held, and unused."""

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
        index = {robot: i for i, robot in enumerate(model.robot_ids)}
        self.sources = np.array([index[source] for source, _ in model.edges], dtype=np.intp)[self.edges]

    def decide(self, t, headings, speed, held_steps, stamps, published, timeout):
        """The followers' decisions at time ``t`` (:meth:`TeamConsensus.decide`) from the states
        their edges hold: ``held_steps`` (runs, edges) the step of each (-1: none yet),
        ``published`` (n, runs, robots, 2) every agent's consensus state of the steps so far."""
        R = len(speed)
        shape = (R, *self.team.weights.shape)
        m = held_steps[:, self.edges]
        held = m >= 0
        mk = np.where(held, m, 0)
        heard = np.zeros(shape, dtype=bool).reshape(R, -1)
        stamp, heading, spd = (np.zeros(shape).reshape(R, -1) for _ in range(3))
        heard[:, self.slots] = held
        stamp[:, self.slots] = stamps[mk]
        state = np.where(held[..., None], published[mk, np.arange(R)[:, None], self.sources], 0.0)
        heading[:, self.slots], spd[:, self.slots] = state[..., 0], state[..., 1]
        return self.team.decide(
            t,
            headings,
            speed,
            heard.reshape(shape),
            stamp.reshape(shape),
            heading.reshape(shape),
            spd.reshape(shape),
            timeout,
        )


def _disturbances(per_run: list[list[ActuatorDisturbance]]) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """(disturbed (runs, 1), {key: (runs, robots)}): :func:`~cmas_common.impairments.disturb_command`'s
    arguments for every robot of every run, and the runs where some robot is disturbed (the
    simulator applies it to those only); None if none is."""
    values = {key: np.array([[getattr(d, key) for d in run] for run in per_run]) for key in ActuatorDisturbance.KEYS}
    disturbed = np.any([v.any(axis=1) for v in values.values()], axis=0)[:, None]
    return (disturbed, values) if disturbed.any() else None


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
        groups.setdefault(team_key(scenario, resolved[i]), []).append(i)
    out: list[TeamRun | None] = [None] * len(scenarios)
    for members in groups.values():
        first = scenarios[members[0]]
        batch = simulate_team(team_model(first, resolved[members[0]]), [run_spec_of(scenarios[i]) for i in members])
        for r, i in enumerate(members):
            out[i] = TeamRun(batch, r)
    return [run for run in out if run is not None]
