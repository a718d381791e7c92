"""The formation team offline (ROS-free, plain numpy): the leader on a circle, N followers with the
distributed leader observer, the formation law and the safety filter in every agent.

Every agent decides at the control period T (50 Hz by default) and its command is held until the
next decision; the unicycle is integrated exactly (the arc of the held command). The leader tracks
a circle with Kanayama's law (:mod:`cmas_leader.kanayama`) and filters its command like everyone.
Each agent publishes one message per period after it decides: its true pose, its command and,
for a follower, its leader estimate (the leader's is its own state). A message published at step
s reaches each other agent at step s + max(1, ceil(delay / T)) unless lost (probability ``loss``,
independent per message and receiver, seeded); a receiver keeps the last one it got. The
observer uses its neighbours' messages over the communication graph (and the leader's where
m_i > 0); the safety filter uses every agent's last message within ``sensing_range`` (the states
on the network, with their ages).

:func:`simulate_formation` returns a :class:`FormationRun`: poses, formation and estimate errors,
filter activity, the minimum pairwise distance with its time and pair, collisions from the true
poses; :meth:`FormationRun.summary` its scalar figures. Every follower's filter sits in a
:class:`~cmas_common.safety.DeadlockBreaker` (``deadlock_breaker``); ``assign_places`` gives the
places by proximity at the start. :func:`sweep_point` runs a flat dict of parameters and returns
scalar figures, for sweeps (benchmarks/formation_sweep.py); ``bodies`` makes a team of different
robots (:mod:`cmas_tools.analysis.formation_scenario` maps a scenario's). docs/formation.md has
the measurements.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.fields import Fields
from cmas_common.safety import DeadlockBreaker, SafetyFilter
from cmas_common.safety_layer import TeamBodies
from cmas_follower.formation import FormationTracker, assign_places, circle, place_reference
from cmas_follower.graph import CommunicationGraph
from cmas_follower.leader_observer import LeaderEstimate, LeaderObserver
from cmas_leader.kanayama import KanayamaController
from cmas_leader.tracking import ReferenceSample

__all__ = [
    "BURGER",
    "SWEEP_DEFAULTS",
    "FormationRun",
    "FormationSetup",
    "circle_start",
    "scalar_figures",
    "simulate_formation",
    "sweep_point",
    "sweep_setup",
]

#: TurtleBot3 Burger limits.
BURGER = ActuatorLimits(0.22, 2.84)


@dataclass(frozen=True)
class FormationSetup:
    """A formation mission.

    ``offsets`` (N, 2): each follower's place in the leader's frame; ``graph``: the followers'
    communication graph (L, M); ``initial_poses`` (N + 1, 3): the leader's, then the followers';
    the leader's reference is the counter-clockwise circle of ``radius`` m about ``centre`` at
    ``speed`` m/s, starting at the leader's reference pose at t = 0 (``reference_phase`` rad).
    """

    offsets: np.ndarray
    graph: CommunicationGraph
    initial_poses: np.ndarray
    duration: float
    radius: float = 2.0
    speed: float = 0.15
    centre: tuple[float, float] = (0.0, 0.0)
    reference_phase: float = -math.pi / 2
    period: float = 0.02
    limits: ActuatorLimits = BURGER
    min_distance: float = 0.3
    footprint: float = 0.178
    delay: float = 0.0
    loss: float = 0.0
    seed: int = 0
    safety: bool = True
    obstacles: Sequence[Sequence[float]] = ()
    arena: Sequence[float] | None = None
    sensing_range: float = 2.0
    observer_gain: float = 5.0
    timeout: float = 0.5
    localization_error: float = 0.0
    safety_options: dict = field(default_factory=dict)
    deadlock_breaker: bool = True
    assign_places: bool = False
    breaker_options: dict = field(default_factory=dict)
    #: a team of different robots: each agent's footprint and limits, ids "0" (the leader) to "N"
    bodies: TeamBodies | None = None

    def __post_init__(self):
        n = len(self.graph.followers)
        offsets = np.asarray(self.offsets, dtype=float)
        poses = np.asarray(self.initial_poses, dtype=float)
        if offsets.shape != (n, 2):
            raise ValueError(f"offsets: expected shape ({n}, 2) for {n} followers, got {offsets.shape}")
        if poses.shape != (n + 1, 3):
            raise ValueError(f"initial_poses: expected shape ({n + 1}, 3) (the leader first), got {poses.shape}")
        args = Fields.arguments(
            duration=self.duration, radius=self.radius, speed=self.speed, period=self.period,
            delay=self.delay, loss=self.loss, sensing_range=self.sensing_range,
        )  # fmt: skip
        for name in ("duration", "radius", "speed", "period", "sensing_range"):
            args.number(name, positive=True)
        args.number("delay", nonnegative=True, unit="s")
        args.number("loss", minimum=0.0, maximum=0.99)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "initial_poses", poses)

    def reference(self, t: float) -> ReferenceSample:
        """The leader's reference at time t."""
        omega = self.speed / self.radius
        angle = self.reference_phase + omega * t
        x = self.centre[0] + self.radius * math.cos(angle)
        y = self.centre[1] + self.radius * math.sin(angle)
        return ReferenceSample(x, y, angle + math.pi / 2, self.speed, omega)

    @property
    def lap(self) -> float:
        """s, the reference's lap time."""
        return 2.0 * math.pi * self.radius / self.speed


def circle_start(offsets, radius=2.0, speed=0.15, phase=-math.pi / 2, displacement=0.3, seed=0) -> np.ndarray:
    """(N + 1, 3) initial poses: the leader on its reference at t = 0, each follower at its place
    moved ``displacement`` m in a seeded random direction, heading the place's own path."""
    rng = np.random.default_rng(seed)
    leader = (radius * math.cos(phase), radius * math.sin(phase), phase + math.pi / 2, speed, speed / radius)
    poses = [leader[:3]]
    for offset in np.asarray(offsets, dtype=float):
        x, y, heading, _, _ = place_reference(leader, offset)
        direction = rng.uniform(0, 2 * math.pi)
        poses.append((x + displacement * math.cos(direction), y + displacement * math.sin(direction), heading))
    return np.array(poses, dtype=float)


@dataclass(frozen=True)
class FormationRun:
    """The series of one run (K steps, A = N + 1 agents, the leader at index 0).

    ``t`` (K + 1,) and ``poses`` (K + 1, A, 3): true poses at every decision and the end;
    ``commands`` (K, A, 2): what each agent sent; ``nominal`` (K, A, 2): before the filter;
    ``formation_error`` (K, N): m, each follower's distance to its place (from the leader's true
    pose); ``heading_error`` (K, N): rad, against its place's own path (the place of the leader's
    true pose moving at the reference's v_r, omega_r); ``estimate_error`` (K, N, 4):
    position (m), heading (rad), v, omega errors of its leader estimate (NaN before its first);
    ``filter_changed``, ``filter_infeasible`` (K, A) bool, ``filter_change`` (K, A);
    ``distances`` (K + 1,): the smallest pairwise distance at each instant; ``min_distance`` with
    ``min_distance_time`` and ``min_distance_pair``; ``collisions``: pairs entering contact
    (centres closer than the footprint), ``collision_steps``: pair-instants in contact.
    """

    setup: FormationSetup
    places: np.ndarray
    t: np.ndarray
    poses: np.ndarray
    commands: np.ndarray
    nominal: np.ndarray
    formation_error: np.ndarray
    heading_error: np.ndarray
    estimate_error: np.ndarray
    filter_changed: np.ndarray
    filter_change: np.ndarray
    filter_infeasible: np.ndarray
    circulating: np.ndarray
    distances: np.ndarray
    min_distance: float
    min_distance_time: float
    min_distance_pair: tuple[int, int]
    collisions: int
    collision_steps: int

    def summary(self) -> dict:
        """The run's figures: per follower the time it is last outside 5 cm of its place, the
        RMS formation error over the second half and the largest |heading error| over the last
        quarter; the filter's activity; the minimum distance and collisions."""
        k = len(self.formation_error)
        half, quarter = k // 2, (3 * k) // 4
        outside = self.formation_error > 0.05
        settled = [
            float(self.t[np.flatnonzero(outside[:, i])[-1] + 1]) if outside[:, i].any() else 0.0
            for i in range(outside.shape[1])
        ]
        return {
            "lap_s": self.setup.lap,
            "within_5cm_from_s": settled,
            "rms_second_half_m": np.sqrt(np.mean(self.formation_error[half:] ** 2, axis=0)).tolist(),
            "steady_heading_error_rad": np.max(np.abs(self.heading_error[quarter:]), axis=0).tolist(),
            "estimate_position_error_end_m": self.estimate_error[-1, :, 0].tolist(),
            "filter_changed_fraction": self.filter_changed.mean(axis=0).tolist(),
            "filter_largest_change": self.filter_change.max(axis=0).tolist(),
            "filter_infeasible_steps": self.filter_infeasible.sum(axis=0).tolist(),
            "circulating_steps": self.circulating.sum(axis=0).tolist(),
            "min_distance_m": self.min_distance,
            "min_distance_time_s": self.min_distance_time,
            "min_distance_pair": list(self.min_distance_pair),
            "collisions": self.collisions,
        }


def _arc(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Every pose after dt at its held (v, omega): the exact arc, as its chord."""
    half = 0.5 * omega * dt
    safe = np.where(half == 0, 1.0, half)
    chord = v * dt * np.where(half == 0, 1.0, np.sin(safe) / safe)
    heading = poses[:, 2] + half
    return np.column_stack(
        [poses[:, 0] + chord * np.cos(heading), poses[:, 1] + chord * np.sin(heading), poses[:, 2] + 2 * half]
    )


def simulate_formation(setup: FormationSetup) -> FormationRun:
    """Run ``setup`` (module docstring) and return its series."""
    T = setup.period
    steps = int(round(setup.duration / T))
    team = _Team.start(setup, steps)
    lag = max(1, math.ceil(setup.delay / T - 1e-9))
    rng = np.random.default_rng(setup.seed)
    leader_law = KanayamaController()
    for k in range(steps):
        t = k * T
        arrived = k - lag
        if arrived >= 0:
            kept = rng.random((team.agents, team.agents)) >= setup.loss
            team.last = np.where(kept, arrived, team.last)
        ref = setup.reference(t)
        leader_cmd = leader_law.command(team.poses[0], ref)
        team.nominal[k, 0] = leader_cmd.v, leader_cmd.omega
        error = math.hypot(ref.x - team.poses[0, 0], ref.y - team.poses[0, 1])
        team.commands[k, 0] = team.filtered(k, 0, error)
        leader_state = (*team.poses[0], *team.commands[k, 0])
        for i in range(team.agents - 1):
            team.follower_step(k, i, leader_state, ref)
        team.sent_poses[k] = team.poses
        team.sent_states[k, 0] = (*leader_state, t)
        team.poses = _arc(team.poses, team.commands[k, :, 0], team.commands[k, :, 1], T)
        team.out_poses[k + 1] = team.poses
    return _run(
        setup,
        team.places,
        team.out_poses,
        team.commands,
        team.nominal,
        team.formation_error,
        team.heading_error,
        team.estimate_error,
        team.activity,
    )


@dataclass
class _Team:
    """The state of :func:`simulate_formation`'s team: the agents' laws and what they sent and
    heard (``last[a, b]``: the step of the last message a has from b), and the series."""

    setup: FormationSetup
    places: np.ndarray
    trackers: list
    observers: list
    sources: list
    filters: list
    poses: np.ndarray
    sent_poses: np.ndarray
    sent_states: np.ndarray
    last: np.ndarray
    out_poses: np.ndarray
    commands: np.ndarray
    nominal: np.ndarray
    formation_error: np.ndarray
    heading_error: np.ndarray
    estimate_error: np.ndarray
    activity: tuple
    others: list

    @property
    def agents(self) -> int:
        return len(self.poses)

    @classmethod
    def start(cls, setup: FormationSetup, steps: int) -> _Team:
        graph = setup.graph
        n = len(graph.followers)
        agents = n + 1
        places = setup.offsets
        if setup.assign_places:
            places = setup.offsets[assign_places(setup.initial_poses[1:, :2], setup.initial_poses[0], setup.offsets)]
        observers = [
            LeaderObserver.from_graph(graph, f, gain=setup.observer_gain, timeout=setup.timeout)
            for f in graph.followers
        ]
        out_poses = np.zeros((steps + 1, agents, 3))
        out_poses[0] = setup.initial_poses
        return cls(
            setup=setup,
            places=places,
            trackers=[FormationTracker(places[i], _limits(setup, i + 1)) for i in range(n)],
            observers=observers,
            sources=[[graph.index(j) + 1 for j in obs.neighbour_weights] for obs in observers],
            filters=[_agent_filter(setup, a) for a in range(agents)],
            poses=setup.initial_poses.copy(),
            sent_poses=np.zeros((steps, agents, 3)),
            sent_states=np.full((steps, agents, 6), np.nan),  # a leader state or estimate, with its stamp
            last=np.full((agents, agents), -1),
            out_poses=out_poses,
            commands=np.zeros((steps, agents, 2)),
            nominal=np.zeros((steps, agents, 2)),
            formation_error=np.zeros((steps, n)),
            heading_error=np.zeros((steps, n)),
            estimate_error=np.full((steps, n, 4), np.nan),
            activity=(
                np.zeros((steps, agents), dtype=bool),
                np.zeros((steps, agents)),
                np.zeros((steps, agents), dtype=bool),
                np.zeros((steps, agents), dtype=bool),
            ),
            others=[np.array([b for b in range(agents) if b != a]) for a in range(agents)],
        )

    def filtered(self, k: int, a: int, error: float | None) -> tuple[float, float]:
        """Agent a's nominal command of step k through its filter."""
        return _filtered(
            self.filters[a],
            self.setup,
            k,
            a,
            self.poses,
            self.nominal[k, a],
            self.last,
            self.sent_poses,
            self.others,
            self.setup.period,
            out=self.activity,
            error=error,
        )

    def follower_step(self, k: int, i: int, leader_state: tuple, ref: ReferenceSample) -> None:
        """Follower i's step k: its observer on what it heard, its place, its filter."""
        a, t = i + 1, k * self.setup.period
        heard = {}
        for j, b in zip(self.observers[i].neighbour_weights, self.sources[i], strict=True):
            s = self.last[a, b]
            if s >= 0 and np.isfinite(self.sent_states[s, b, 0]):
                heard[j] = LeaderEstimate(*self.sent_states[s, b])
        s = self.last[a, 0]
        leader_msg = LeaderEstimate(*self.sent_states[s, 0]) if self.observers[i].leader_weight > 0 and s >= 0 else None
        estimate = self.observers[i].update(t, heard, leader_msg)
        distance = None
        if estimate is None:
            self.nominal[k, a] = 0.0, 0.0
        else:
            cmd = self.trackers[i].command(self.poses[a], estimate)
            self.nominal[k, a], distance = (cmd.v, cmd.omega), cmd.distance
            self.estimate_error[k, i] = _estimate_error(estimate, leader_state)
        self.commands[k, a] = self.filtered(k, a, distance)
        place = place_reference((*self.poses[0], ref.v, ref.omega), self.places[i])
        self.formation_error[k, i] = math.hypot(place[0] - self.poses[a, 0], place[1] - self.poses[a, 1])
        self.heading_error[k, i] = math.remainder(place[2] - self.poses[a, 2], 2 * math.pi)
        if estimate is not None:
            self.sent_states[k, a] = (estimate.x, estimate.y, estimate.heading, estimate.v, estimate.omega, t)


def _limits(setup: FormationSetup, a: int) -> ActuatorLimits:
    """Agent a's limits: its own in a team of different robots."""
    if setup.bodies is None:
        return setup.limits
    return ActuatorLimits(setup.bodies.v_max[a], setup.bodies.omega_max[a])


def _agent_filter(setup: FormationSetup, a: int) -> SafetyFilter | DeadlockBreaker:
    """Agent a's safety filter, a follower's inside a deadlock breaker unless ``setup`` says not."""
    footprint = setup.footprint if setup.bodies is None else setup.bodies.footprints[a]
    f = SafetyFilter(
        _limits(setup, a),
        setup.min_distance,
        period=setup.period,
        obstacles=setup.obstacles,
        arena=setup.arena,
        body_radius=footprint / 2,
        localization_error=setup.localization_error,
        **setup.safety_options,
    )
    return DeadlockBreaker(f, **setup.breaker_options) if setup.deadlock_breaker and a > 0 else f


def _filtered(f, setup, k, a, poses, command, last, sent_poses, others, T, out, error=None) -> tuple[float, float]:
    """Agent a's command after its safety filter, against what it last heard within range."""
    v, omega = float(command[0]), float(command[1])
    if not setup.safety:
        return _limits(setup, a).saturate(v, omega)
    changed, change, infeasible, circulating = out
    senders = others[a]
    steps = last[a, senders]
    heard = steps >= 0
    senders, steps = senders[heard], steps[heard]
    seen = sent_poses[steps, senders]
    near = np.hypot(seen[:, 0] - poses[a, 0], seen[:, 1] - poses[a, 1]) <= setup.sensing_range
    seen, steps = seen[near], steps[near]
    bodies: dict = {}
    if setup.bodies is not None and len(seen):  # the neighbours' sizes and limits
        bodies = setup.bodies.neighbours(str(a), [str(b) for b in senders[near]])
    if isinstance(f, DeadlockBreaker):
        circulating[k, a] = f.circulating
        result = f.filter(poses[a], v, omega, seen[:, :2], seen[:, 2], (k - steps) * T, error=error, **bodies)
    else:
        result = f.filter(poses[a], v, omega, seen[:, :2], seen[:, 2], (k - steps) * T, **bodies)
    changed[k, a], change[k, a], infeasible[k, a] = result.changed, result.change, result.infeasible
    return result.v, result.omega


def _touching(setup: FormationSetup, pair_i: np.ndarray, pair_j: np.ndarray):
    """The centre distance at which each pair touches: the footprint, or (f_i + f_j) / 2."""
    if setup.bodies is None:
        return setup.footprint
    footprints = np.asarray(setup.bodies.footprints)
    return (footprints[pair_i] + footprints[pair_j]) / 2


def _estimate_error(estimate: LeaderEstimate, leader_state) -> tuple[float, float, float, float]:
    x, y, heading, v, omega = leader_state
    return (
        math.hypot(estimate.x - x, estimate.y - y),
        math.remainder(estimate.heading - heading, 2 * math.pi),
        estimate.v - v,
        estimate.omega - omega,
    )


def _run(setup, places, poses, commands, nominal, formation_error, heading_error, estimate_error, activity):
    changed, change, infeasible, circulating = activity
    steps = len(commands)
    t = np.arange(steps + 1) * setup.period
    n_agents = poses.shape[1]
    pair_i, pair_j = np.triu_indices(n_agents, 1)
    diff = poses[:, pair_i, :2] - poses[:, pair_j, :2]
    d = np.sqrt((diff**2).sum(axis=2))  # (K + 1, pairs)
    flat = int(np.argmin(d))
    k_min, p_min = divmod(flat, d.shape[1])
    contact = d < _touching(setup, pair_i, pair_j)
    entering = contact & ~np.vstack([np.zeros((1, d.shape[1]), dtype=bool), contact[:-1]])
    return FormationRun(
        setup=setup,
        places=places,
        t=t,
        poses=poses,
        commands=commands,
        nominal=nominal,
        formation_error=formation_error,
        heading_error=heading_error,
        estimate_error=estimate_error,
        filter_changed=changed,
        filter_change=change,
        filter_infeasible=infeasible,
        circulating=circulating,
        distances=d.min(axis=1),
        min_distance=float(d[k_min, p_min]),
        min_distance_time=float(t[k_min]),
        min_distance_pair=(int(pair_i[p_min]), int(pair_j[p_min])),
        collisions=int(entering.sum()),
        collision_steps=int(contact.sum()),
    )


#: The parameters :func:`sweep_point` reads, with their defaults.
SWEEP_DEFAULTS = {
    "loss": 0.0,
    "delay": 0.0,
    "seed": 0,
    "robots": 5,
    "min_distance": 0.3,
    "duration": 100.0,
    "spacing": 0.6,
    "displacement": 0.3,
    "safety": True,
    "deadlock_breaker": True,
}


def sweep_setup(params: dict) -> FormationSetup:
    """The formation mission of a flat dict of parameters (:data:`SWEEP_DEFAULTS`; an unknown key
        is refused): ``robots`` followers on ``circle(robots, spacing)`` round the leader, followers 1-3
        hearing the leader and follower i follower i - 3 (Fig. 4's graph for five), the reference the
        2 m circle at 0.15 m/s slowed so that the outermost place needs at most 0.85 v_max (4 m for
        more than five), the followers ``displacement`` m off their places (seeded; a draw with two agents closer than
    0.5 m is drawn again, so that every start is safe with a margin)."""
    unknown = set(params) - set(SWEEP_DEFAULTS)
    if unknown:
        raise ValueError(f"sweep parameters: unknown {sorted(unknown)}, expected some of {list(SWEEP_DEFAULTS)}")
    p = SWEEP_DEFAULTS | params
    n = Fields.arguments(robots=p["robots"]).integer("robots", minimum=1)
    places = circle(n, float(p["spacing"]))
    if n == 5:
        graph = CommunicationGraph.paper_fig4()
    else:
        followers = [f"follower_{i}" for i in range(1, n + 1)]
        edges = [(followers[i], followers[i - 3], 1.0) for i in range(3, n)]
        graph = CommunicationGraph.from_edges(followers, edges, {f: 1.0 for f in followers[: min(3, n)]})
    radius = 2.0 if n <= 5 else 4.0
    assert BURGER.v_max is not None
    reach = radius + float(np.max(np.hypot(places[:, 0], places[:, 1])))
    speed = min(0.15, 0.85 * BURGER.v_max * radius / reach)
    start = _spread_start(places, radius, speed, float(p["displacement"]), int(p["seed"]))
    return FormationSetup(
        places, graph, start, duration=float(p["duration"]), radius=radius, speed=speed,
        min_distance=float(p["min_distance"]), delay=float(p["delay"]), loss=float(p["loss"]),
        seed=int(p["seed"]), safety=bool(p["safety"]), deadlock_breaker=bool(p["deadlock_breaker"]),
    )  # fmt: skip


def _spread_start(places, radius, speed, displacement, seed, apart=0.5) -> np.ndarray:
    """:func:`circle_start` with the first of the seeds seed * 1000 + 0, 1, ... whose agents all
    start ``apart`` m or more from each other."""
    for attempt in range(1000):
        start = circle_start(places, radius, speed, displacement=displacement, seed=seed * 1000 + attempt)
        d = np.hypot(*(start[:, None, :2] - start[None, :, :2]).transpose(2, 0, 1))
        if d[np.triu_indices(len(start), 1)].min() >= apart:
            return start
    raise ValueError(f"no start with every agent {apart} m from the others in 1000 draws")


def sweep_point(params: dict) -> dict:
    """One point of a sweep: the run of :func:`sweep_setup` (``params``) as :func:`scalar_figures`."""
    return scalar_figures(simulate_formation(sweep_setup(params)))


def scalar_figures(run: FormationRun) -> dict:
    """A run's figures as scalars, for a sweep's table: ``min_distance_m``, ``collisions``,
    ``formation_rms_m`` (the worst follower's RMS over the second half), ``time_to_place_s`` (the
    last follower within 5 cm for good; NaN if one never is), ``heading_error_rad`` (the largest
    over the last quarter), ``filter_active`` (fraction of agent-steps the filter changed),
    ``filter_largest_change``, ``infeasible_steps``, ``circulating_steps``."""
    s = run.summary()
    last = max(s["within_5cm_from_s"])
    return {
        "min_distance_m": s["min_distance_m"],
        "collisions": s["collisions"],
        "formation_rms_m": max(s["rms_second_half_m"]),
        "time_to_place_s": last if last < run.t[-2] else math.nan,
        "heading_error_rad": max(s["steady_heading_error_rad"]),
        "filter_active": float(run.filter_changed.mean()),
        "filter_largest_change": max(s["filter_largest_change"]),
        "infeasible_steps": sum(s["filter_infeasible_steps"]),
        "circulating_steps": sum(s["circulating_steps"]),
    }
