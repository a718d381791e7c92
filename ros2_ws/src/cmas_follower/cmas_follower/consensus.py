"""The leader-follower consensus protocol of Section 5, eqs. (30)-(34) (ROS-free).

Each follower i holds two consensus states, its heading phi_i and its speed v_i, and runs

    phi_i' = sum_j a_ij (phi_j - phi_i) + m_i (phi_0 - phi_i)        (30)
    v_i'   = sum_j a_ij (v_j - v_i)     + m_i (v_0 - v_i)

using only what it hears: its in-neighbours' (phi_j, v_j) and, if m_i > 0, the leader's
(phi_0, v_0). It drives with v = v_i and omega = phi_i', so the heading state is the robot's
measured heading and the unicycle (eq. 4) integrates it. Stacked over the team this is
x' = -(L + M) x + M 1 x_0 for x = phi or v, eqs. (33)-(34) (:func:`team_rates`).

Headings are **unwrapped** (continuous, not reduced to [-pi, pi)): the protocol is linear in
phi, so a 2*pi jump where a wrapped heading crosses +-pi would look like a full-turn
disagreement and command a spin. On the paper's circle the leader's heading grows by 2*pi per
lap and the followers' grow with it; at steady state they lag it by omega_r (L + M)^-1 1
(errata, "Followers"). The caller unwraps odometry yaw before passing it in, and all agents
must start on the same 2*pi branch (the paper's all start at pi/2).

Positions are not controlled: followers keep their initial offsets up to the transient.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping
from dataclasses import dataclass

import numpy as np

from cmas_common.fields import Fields

__all__ = [
    "DECISION_STATUSES",
    "STALE_PREFIX",
    "AgentState",
    "FollowerCommand",
    "FollowerConsensus",
    "TeamConsensus",
    "TeamDecision",
    "consensus_rate",
    "team_rates",
]

AgentId = Hashable


def consensus_rate(
    own: float,
    neighbour_values: Mapping[AgentId, float],
    weights: Mapping[AgentId, float],
    leader_value: float | None = None,
    leader_weight: float = 0.0,
) -> float:
    """Right-hand side of (30) for one follower and one state (heading or speed).

    Parameters
    ----------
    own : the follower's value x_i.
    neighbour_values : {j: x_j} for exactly the neighbours in ``weights``.
    weights : {j: a_ij}, i hears j.
    leader_value : x_0; required when ``leader_weight`` > 0, ignored otherwise.
    leader_weight : m_i >= 0.

    Returns
    -------
    sum_j a_ij (x_j - x_i) + m_i (x_0 - x_i)
    """
    missing = [j for j in weights if j not in neighbour_values]
    if missing:
        raise ValueError(f"neighbour_values: no value from neighbour(s) {missing}")
    extra = [j for j in neighbour_values if j not in weights]
    if extra:
        raise ValueError(f"neighbour_values: {extra} are not neighbours (neighbours: {list(weights)})")
    rate = 0.0
    for j, a_ij in weights.items():
        rate += a_ij * (float(neighbour_values[j]) - own)
    if leader_weight > 0:
        if leader_value is None:
            raise ValueError("leader_value: required when leader_weight > 0")
        rate += leader_weight * (float(leader_value) - own)
    if not math.isfinite(rate):
        raise ValueError(f"consensus rate is not finite ({rate}); check the inputs")
    return rate


def team_rates(L, M, states, leader_state) -> np.ndarray:
    """Global form (33)-(34): -(L + M) x + M 1 x_0.

    ``L`` (N, N); ``M`` (N, N) diagonal or its diagonal (N,); ``states`` (N,) or (N, k) (e.g.
    columns phi and v); ``leader_state`` a scalar or (k,).
    """
    L = np.asarray(L, dtype=float)
    M = np.asarray(M, dtype=float)
    M = np.diag(M) if M.ndim == 1 else M
    x = np.asarray(states, dtype=float)
    x0 = np.asarray(leader_state, dtype=float)
    pinned = M @ np.ones(len(x))
    leader_term = np.outer(pinned, x0) if x.ndim == 2 else pinned * x0
    return -(L + M) @ x + leader_term


@dataclass(frozen=True)
class AgentState:
    """What an agent publishes for the agents downstream: unwrapped heading (rad), speed (m/s)."""

    heading: float
    speed: float


@dataclass(frozen=True)
class FollowerCommand:
    """One control step's output: drive with (v, omega); ``speed_rate`` is v_i' at this step.

    ``v`` is v_i at the step's instant, which is also the speed the follower publishes with
    its heading for that instant.
    """

    v: float
    omega: float
    speed_rate: float


class FollowerConsensus:
    """One follower's side of the protocol: holds v_i, turns neighbour states into commands.

    Parameters
    ----------
    neighbour_weights : {j: a_ij} of the followers this one hears.
    leader_weight : m_i >= 0 (> 0 if it hears the leader).
    initial_speed : v_i(0), m/s.
    integration : how v_i advances over a control step of length dt, the neighbours' and the
        leader's values held:
        ``'exact'`` (default) -- the exact solution of the linear ODE under that hold,
        v_i <- v* + (v_i - v*) exp(-k dt), k = sum_j a_ij + m_i, v* its equilibrium; stable for
        any dt and weights;
        ``'euler'`` -- v_i <- v_i + dt v_i' (stable only for k dt < 2).
    allow_isolated : accept no neighbour and no leader weight (a follower cut off by the graph in
        force of a switching schedule, :mod:`cmas_follower.topology`): both rates are then 0, so a
        step holds v_i and commands omega = 0. A fixed graph refuses it (False, the default).
    """

    def __init__(
        self,
        neighbour_weights: Mapping[AgentId, float],
        leader_weight: float = 0.0,
        initial_speed: float = 0.0,
        integration: str = "exact",
        *,
        allow_isolated: bool = False,
    ):
        weights = Fields("", "neighbour_weights", neighbour_weights)
        self.neighbour_weights = {j: weights.number(j, positive=True) for j in weights.data}
        args = Fields.arguments(leader_weight=leader_weight, initial_speed=initial_speed, integration=integration)
        self.leader_weight = args.number("leader_weight", nonnegative=True)
        if not self.neighbour_weights and self.leader_weight == 0 and not allow_isolated:
            raise ValueError("a follower needs at least one neighbour or a leader weight")
        self._speed = args.number("initial_speed")
        self.integration = args.text("integration", choices=("exact", "euler"))

    @classmethod
    def from_graph(
        cls, graph, agent: AgentId, initial_speed: float = 0.0, integration: str = "exact"
    ) -> FollowerConsensus:
        """The protocol of follower ``agent`` of a :class:`~cmas_follower.graph.CommunicationGraph`."""
        return cls(graph.in_neighbours(agent), graph.leader_weight(agent), initial_speed, integration)

    def reweight(self, neighbour_weights: Mapping[AgentId, float], leader_weight: float = 0.0) -> None:
        """Switch to other weights (a switching graph, :mod:`cmas_follower.topology`), keeping the
        speed state v_i: the next step runs eq. (30) with the new a_ij and m_i from the v_i the last
        step left. No neighbour and no leader weight is accepted (cut off: the step holds v_i)."""
        weights = Fields("", "neighbour_weights", neighbour_weights)
        new = {j: weights.number(j, positive=True) for j in weights.data}
        m_i = Fields.arguments(leader_weight=leader_weight).number("leader_weight", nonnegative=True)
        self.neighbour_weights, self.leader_weight = new, m_i

    @property
    def speed(self) -> float:
        """The speed state v_i (after the last step: v_i at the next control instant)."""
        return self._speed

    @property
    def hears_leader(self) -> bool:
        return self.leader_weight > 0

    def step(
        self,
        heading: float,
        neighbours: Mapping[AgentId, AgentState | tuple[float, float]],
        leader: AgentState | tuple[float, float] | None,
        dt: float,
        turn_rate_feedforward: float | None = None,
    ) -> FollowerCommand:
        """One control step at instant t_k.

        Parameters
        ----------
        heading : this robot's measured, unwrapped heading phi_i(t_k).
        neighbours : {j: (heading_j, speed_j)} last heard from every in-neighbour.
        leader : (heading_0, speed_0) last heard from the leader; None if this follower does
            not hear it.
        dt : s until the next control instant (> 0), for the speed update.
        turn_rate_feedforward : rad/s, the leader's turn rate as the follower's observer estimates
            it, added to omega (None: eq. 30 alone). Under a leader turning at omega_0 the errors
            phi_0 - phi_i then obey e' = -(L + M) e + (omega_0 - estimate) 1, so a right estimate
            leaves no steady lag.

        Returns
        -------
        FollowerCommand with v = v_i(t_k), omega = phi_i' (eq. 30, plus the feedforward);
        afterwards :attr:`speed` holds v_i(t_{k+1}).
        """
        if isinstance(dt, bool) or not _finite(dt) or dt <= 0:
            raise ValueError(f"dt: expected a positive step, got {dt!r}")
        if not _finite(heading):
            raise ValueError(f"heading: expected a finite number, got {heading!r}")
        states = {j: _as_state(s, f"neighbours[{j!r}]") for j, s in neighbours.items()}
        leader_state = _as_state(leader, "leader") if leader is not None else None
        if self.hears_leader and leader_state is None:
            raise ValueError("leader: this follower hears the leader (leader_weight > 0) but got no leader state")
        weights, m_i = self.neighbour_weights, self.leader_weight
        leader_heading = leader_state.heading if leader_state else None
        leader_speed = leader_state.speed if leader_state else None
        omega = consensus_rate(float(heading), {j: s.heading for j, s in states.items()}, weights, leader_heading, m_i)
        if turn_rate_feedforward is not None:
            omega += turn_rate_feedforward
        v = self._speed
        speed_rate = consensus_rate(v, {j: s.speed for j, s in states.items()}, weights, leader_speed, m_i)
        if self.integration == "euler":
            self._speed = v + dt * speed_rate
        else:
            gain = sum(weights.values()) + m_i
            if gain == 0:  # cut off (allow_isolated, reweight): v_i' = 0, v_i held
                self._speed = v
            else:
                equilibrium = v + speed_rate / gain
                self._speed = equilibrium + (v - equilibrium) * math.exp(-gain * dt)
        return FollowerCommand(v=v, omega=omega, speed_rate=speed_rate)

    def __repr__(self) -> str:
        return (
            f"FollowerConsensus(neighbour_weights={self.neighbour_weights}, "
            f"leader_weight={self.leader_weight}, speed={self._speed}, "
            f"integration={self.integration!r})"
        )


#: How :func:`follower_decision`'s status of a stop for a stale source begins (then the source and its age).
STALE_PREFIX = "stale neighbour "


def follower_decision(
    consensus: FollowerConsensus,
    heard: Mapping[AgentId, tuple[float, ...]],
    leader_id: AgentId,
    t: float,
    heading: float,
    neighbour_timeout: float,
    dt: float,
    turn_rate_feedforward: float | None = None,
) -> tuple[float, float, str]:
    """One follower's control step at ``t`` from what it has heard: ``(v, omega, status)``.

    ``heard`` maps each source to its last (stamp, heading, speed). Every source the protocol
    needs (its in-neighbours, and ``leader_id`` if it hears the leader) must have been heard and
    be at most ``neighbour_timeout`` s old; otherwise the follower stands still, with the reason
    as status ("waiting for j", "stale neighbour j (... s old)", "bad neighbour data: ...").
    """
    sources = list(consensus.neighbour_weights) + ([leader_id] if consensus.hears_leader else [])
    for source in sources:
        if source not in heard:
            return 0.0, 0.0, f"waiting for {source}"
        age = t - heard[source][0]
        if age > neighbour_timeout:
            return 0.0, 0.0, f"{STALE_PREFIX}{source} ({age:.2f} s old)"
    neighbours = {j: (heard[j][1], heard[j][2]) for j in consensus.neighbour_weights}
    leader = (heard[leader_id][1], heard[leader_id][2]) if consensus.hears_leader else None
    try:
        cmd = consensus.step(heading, neighbours, leader, dt, turn_rate_feedforward)
    except ValueError as exc:  # a neighbour sent a non-finite state
        return 0.0, 0.0, f"bad neighbour data: {exc}"
    return cmd.v, cmd.omega, "ok"


#: The status codes of :meth:`TeamConsensus.decide`, index = code: what :func:`follower_decision`
#: says, without the source's name and age (``ok``, ``waiting for j``, ``stale neighbour j (...)``,
#: ``bad neighbour data: ...``).
DECISION_STATUSES = ("ok", "waiting", "stale", "bad neighbour data")
OK, WAITING, STALE, BAD_DATA = range(len(DECISION_STATUSES))


@dataclass(frozen=True)
class TeamDecision:
    """One control step of every follower of every run, arrays of shape (..., N).

    ``v``, ``omega``: the command (zero where the follower stands still); ``speed``: v_i after the
    step (unchanged where it stands still); ``status``: a code of :data:`DECISION_STATUSES`;
    ``source``: the slot of the source the status names (-1 where ok or bad data).
    """

    v: np.ndarray
    omega: np.ndarray
    speed: np.ndarray
    status: np.ndarray
    source: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.status == OK


class TeamConsensus:
    """The protocol of N followers as arrays, for a batch of runs: :func:`follower_decision` and
    :meth:`FollowerConsensus.step` of every follower at once, over any leading dimensions (runs).

    Built from the followers' :class:`FollowerConsensus` objects, whose arithmetic it repeats
    operation for operation, so each follower of each run gets the scalar path's numbers bit for
    bit (tests/tools/test_team_offline.py checks it): each follower's sources sit in slots in
    :func:`follower_decision`'s order (its neighbours in ``neighbour_weights`` order, then the
    leader if it hears it), the rate of eq. (30) is summed slot by slot from 0.0, and the unused
    slots of followers with fewer sources add exactly 0.0. The exact speed update's gain and
    decay exp(-gain dt) are computed once per follower with the scalar path's expressions; a
    follower with no source (cut off by a switching graph: built with ``allow_isolated``) holds
    v_i and turns at 0, as :meth:`FollowerConsensus.step` does. A switching graph is one
    TeamConsensus per graph, the speed states passed from one to the next.

    Parameters
    ----------
    followers : {follower id: its FollowerConsensus}, in matrix order.
    leader_id : the leader's id (a source like the others, in the slot after the neighbours).
    dt : s, the control period (> 0), as the nodes pass it to the step.

    Attributes
    ----------
    ids : the follower ids; ``slot_sources`` (N, S): the id heard in each slot (None: unused);
    ``weights`` (N, S): a_ij or m_i per slot, 0.0 where unused; ``used`` (N, S) bool.
    """

    def __init__(self, followers: Mapping[AgentId, FollowerConsensus], leader_id: AgentId, dt: float):
        if isinstance(dt, bool) or not _finite(dt) or dt <= 0:
            raise ValueError(f"dt: expected a positive step, got {dt!r}")
        if not followers:
            raise ValueError("followers: expected at least one follower")
        self.ids = tuple(followers)
        self.leader_id = leader_id
        self.dt = float(dt)
        consensus = list(followers.values())
        integrations = {c.integration for c in consensus}
        if len(integrations) != 1:
            raise ValueError(f"integration: expected one integration for the whole team, got {sorted(integrations)}")
        self.integration = integrations.pop()
        slots = [
            list(c.neighbour_weights.items()) + ([(leader_id, c.leader_weight)] if c.hears_leader else [])
            for c in consensus
        ]
        n, s = len(slots), max(1, max(len(row) for row in slots))  # >= 1 slot: a graph may cut all off
        self.slot_sources: list[list[AgentId | None]] = [[j for j, _ in row] + [None] * (s - len(row)) for row in slots]
        self.weights = np.zeros((n, s))
        self.used = np.zeros((n, s), dtype=bool)
        for i, row in enumerate(slots):
            for k, (_, w) in enumerate(row):
                self.weights[i, k], self.used[i, k] = w, True
        # the scalar path's own expressions, per follower (math.exp is not numpy's exp bit for bit)
        self.gain = np.array([sum(c.neighbour_weights.values()) + c.leader_weight for c in consensus])
        self.decay = np.array([math.exp(-g * self.dt) for g in self.gain.tolist()])
        # a follower cut off by a switching graph (allow_isolated): gain 0, v_i held, as the step does
        self.isolated = self.gain == 0
        self._divisor = np.where(self.isolated, 1.0, self.gain)

    @property
    def slots(self) -> int:
        return self.weights.shape[1]

    def rate(self, own: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Eq. (30) for every follower: own (..., N), the values heard per slot (..., N, S);
        :func:`consensus_rate`'s sum, slot by slot from 0.0 (unused slots add 0.0)."""
        delta = np.where(self.used, values - own[..., None], 0.0)
        rate = np.zeros(np.shape(own))
        for k in range(self.slots):
            rate = rate + self.weights[:, k] * delta[..., k]
        return rate

    def decide(
        self,
        t: float,
        heading: np.ndarray,
        speed: np.ndarray,
        heard: np.ndarray,
        stamp: np.ndarray,
        source_heading: np.ndarray,
        source_speed: np.ndarray,
        neighbour_timeout,
    ) -> TeamDecision:
        """:func:`follower_decision` of every follower at time ``t``.

        Parameters
        ----------
        heading : (..., N) the measured, unwrapped headings; speed : (..., N) the speed states v_i.
        heard : (..., N, S) bool, whether the slot's source was ever heard; stamp, source_heading,
            source_speed : (..., N, S) its last (stamp, heading, speed) (any value where not heard).
        neighbour_timeout : s, a scalar or broadcast against (..., N).
        """
        used = self.used
        age = t - stamp
        fail = np.where(
            used & ~heard, WAITING, np.where(used & (age > np.expand_dims(neighbour_timeout, -1)), STALE, OK)
        )
        first = np.argmax(fail != OK, axis=-1)
        status = np.take_along_axis(fail, first[..., None], axis=-1)[..., 0]
        source = np.where(status != OK, first, -1)
        inputs_finite = np.isfinite(heading) & np.all(
            ~used | (np.isfinite(source_heading) & np.isfinite(source_speed)), axis=-1
        )
        omega = self.rate(heading, source_heading)
        speed_rate = self.rate(speed, source_speed)
        bad = (status == OK) & ~(inputs_finite & np.isfinite(omega) & np.isfinite(speed_rate))
        status = np.where(bad, BAD_DATA, status)
        ok = status == OK
        if self.integration == "euler":
            stepped = speed + self.dt * speed_rate
        else:
            equilibrium = speed + speed_rate / self._divisor
            stepped = np.where(self.isolated, speed, equilibrium + (speed - equilibrium) * self.decay)
        return TeamDecision(
            v=np.where(ok, speed, 0.0),
            omega=np.where(ok, omega, 0.0),
            speed=np.where(ok, stepped, speed),
            status=status,
            source=source,
        )


def _finite(value) -> bool:
    """Whether a value received at run time (a heading, a speed, a step) is a finite number; the
    constructor's settings are checked as fields (cmas_common.fields)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)


def _as_state(value, where: str) -> AgentState:
    if isinstance(value, AgentState):
        state = value
    else:
        try:
            heading, speed = value
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected (heading, speed), got {value!r}") from None
        state = AgentState(heading, speed)
    if not (_finite(state.heading) and _finite(state.speed)):
        raise ValueError(f"{where}: expected finite heading and speed, got {value!r}")
    return AgentState(float(state.heading), float(state.speed))
