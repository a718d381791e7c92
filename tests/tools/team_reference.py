"""The team offline's scalar reference: one run robot by robot and message by message, through the
scalar functions the nodes call (:func:`~cmas_follower.consensus.follower_decision`, the
follower's :class:`~cmas_common.impairments.Inbox`, :class:`~cmas_common.delay_line.DelayLine`,
:class:`~cmas_common.angles.HeadingUnwrapper`, the leader's ``command``).

The oracle of tests/tools/test_team_offline.py (each run of a batch of
:func:`cmas_tools.analysis.team_offline.simulate_team` equals it bit for bit) and the baseline of
benchmarks/bench_team_offline.py, which puts this folder on its path to import it.
"""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np

from cmas_common.angles import HeadingUnwrapper
from cmas_common.delay_line import DelayLine
from cmas_common.impairments import ActuatorDisturbance, Inbox, disturb_command
from cmas_common.wire import heading_through_quaternion, time_through_stamp
from cmas_follower.consensus import DECISION_STATUSES, follower_decision
from cmas_sim.kinematics import rk4_step
from cmas_tools.analysis.team_offline.model import RunSpec, TeamModel
from cmas_tools.analysis.team_offline.results import Recorder, TeamBatch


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
    out = Recorder(n, 1, nr)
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
