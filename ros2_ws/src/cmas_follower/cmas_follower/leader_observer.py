"""A distributed observer of the leader's state (ROS-free), in the line of Hong, Hu and Gao,
"Tracking control for multi-agent consensus with an active leader and variable topology"
(Automatica 2006).

Every follower i keeps an estimate xi_i = (x, y, heading, v, omega) of the leader and shares it,
stamped with the time it refers to. At each decision time t_k it

1. propagates its own estimate from its stamp to t_k by the unicycle with (v, omega) held (the
   exact arc, :func:`propagate`);
2. propagates each fresh source to t_k from its stamp the same way: the neighbours' shared
   estimates (weights a_ij) and, where it hears the leader (m_i > 0), the leader's own state;
   a source older than ``timeout`` is not used (one exactly ``timeout`` old is);
3. moves towards their weighted mean xi_bar_i by the fraction beta_i = 1 - exp(-k dt w_i), with
   w_i the sum of the fresh sources' weights, k = ``gain`` (1/s) and dt the time since its last
   update (headings compared modulo 2 pi, so the estimate keeps the leader's branch).

Stacked over the team, for the (v, omega) components of a leader at constant (v_0, omega_0) and
every source fresh each period, this is x+ = (I - B D^-1 (L + M)) x + B D^-1 M 1 x_0 with
B = diag(beta_i) and D = diag(d_i + m_i): a nonnegative matrix whose rows sum to 1 - beta_i m_i /
(d_i + m_i) <= 1, with a deficit exactly at the followers that hear the leader. If every follower
has a directed path from the leader (a spanning tree rooted at the leader, L + M nonsingular)
each row reaches a deficit row, so its spectral radius is < 1 and every follower's (v, omega)
converges geometrically to the leader's, for any k > 0 and any period (beta_i in (0, 1)): no
gain condition beyond k > 0. The heading follows the same linear iteration (all estimates turn by
the same omega once it has converged), then the position (its error obeys a stable linear
iteration driven by the vanishing heading error). A leader whose (v, omega) vary leaves a bounded
error of the order of its acceleration times the observer's time constant (not proved here;
docs/formation.md has the measured figures). Deterministic: no randomness, no clocks.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping
from dataclasses import dataclass

import numpy as np

from cmas_common.fields import Fields

__all__ = ["LeaderEstimate", "LeaderObserver", "iteration_matrix", "propagate"]

AgentId = Hashable


@dataclass(frozen=True)
class LeaderEstimate:
    """A leader state (or an estimate of it) at time ``stamp``: pose (m, m, rad), v (m/s),
    omega (rad/s). The leader's own state message is one, with its commanded v and omega."""

    x: float
    y: float
    heading: float
    v: float
    omega: float
    stamp: float

    def at(self, t: float) -> LeaderEstimate:
        """This state propagated to time ``t`` (v and omega held, the exact arc)."""
        x, y, heading = propagate(self.x, self.y, self.heading, self.v, self.omega, t - self.stamp)
        return LeaderEstimate(x, y, heading, self.v, self.omega, t)

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.heading, self.v, self.omega])

    @property
    def finite(self) -> bool:
        return all(math.isfinite(value) for value in (self.x, self.y, self.heading, self.v, self.omega, self.stamp))


def propagate(x: float, y: float, heading: float, v: float, omega: float, dt: float) -> tuple[float, float, float]:
    """The unicycle's pose after ``dt`` s at constant (v, omega): the exact arc, as its chord
    (length v dt sinc(omega dt / 2), direction heading + omega dt / 2), exact for omega = 0 too."""
    half = 0.5 * omega * dt
    chord = v * dt * (math.sin(half) / half if half != 0 else 1.0)
    return x + chord * math.cos(heading + half), y + chord * math.sin(heading + half), heading + 2.0 * half


class LeaderObserver:
    """One follower's observer of the leader.

    Parameters
    ----------
    neighbour_weights : {j: a_ij > 0}, the followers whose shared estimates this one hears.
    leader_weight : m_i >= 0, > 0 if it hears the leader's own state.
    gain : k, 1/s (> 0): the correction's rate per unit weight.
    timeout : s (> 0), a source older than this is not used.
    """

    def __init__(
        self,
        neighbour_weights: Mapping[AgentId, float],
        leader_weight: float = 0.0,
        gain: float = 5.0,
        timeout: float = 0.5,
    ):
        weights = Fields("", "neighbour_weights", neighbour_weights)
        self.neighbour_weights = {j: weights.number(j, positive=True) for j in weights.data}
        args = Fields.arguments(leader_weight=leader_weight, gain=gain, timeout=timeout)
        self.leader_weight = args.number("leader_weight", nonnegative=True)
        self.gain = args.number("gain", positive=True, unit="1/s")
        self.timeout = args.number("timeout", positive=True, unit="s")
        if not self.neighbour_weights and self.leader_weight == 0:
            raise ValueError("a follower's observer needs at least one neighbour or a leader weight")
        self.estimate: LeaderEstimate | None = None

    @classmethod
    def from_graph(cls, graph, agent: AgentId, gain: float = 5.0, timeout: float = 0.5) -> LeaderObserver:
        """The observer of follower ``agent`` of a :class:`~cmas_follower.graph.CommunicationGraph`."""
        return cls(graph.in_neighbours(agent), graph.leader_weight(agent), gain, timeout)

    def update(
        self,
        t: float,
        neighbours: Mapping[AgentId, LeaderEstimate],
        leader: LeaderEstimate | None = None,
    ) -> LeaderEstimate | None:
        """The estimate at decision time ``t`` from the last estimates heard from the neighbours
        and, if this follower hears it, the leader's last state; None until a first source is
        heard. Sources not in the weights, stale (older than ``timeout``), from the future or not
        finite are left out; with none fresh, the estimate is only propagated."""
        sources = [(neighbours[j], w) for j, w in self.neighbour_weights.items() if j in neighbours]
        if leader is not None and self.leader_weight > 0:
            sources.append((leader, self.leader_weight))
        fresh = [(s.at(t), w) for s, w in sources if s.finite and 0.0 <= t - s.stamp <= self.timeout]
        own = self.estimate
        if own is not None and t < own.stamp:
            raise ValueError(f"t: {t} is before the estimate's stamp {own.stamp}")
        if not fresh:
            self.estimate = None if own is None else own.at(t)
            return self.estimate
        if own is None:
            own, beta = fresh[0][0], 1.0
        else:
            own = own.at(t)
            total = sum(w for _, w in fresh)
            beta = 1.0 - math.exp(-self.gain * (t - self.estimate.stamp) * total)  # type: ignore[union-attr]
        self.estimate = _blend(own, fresh, beta, t)
        return self.estimate

    def __repr__(self) -> str:
        return (
            f"LeaderObserver(neighbour_weights={self.neighbour_weights}, leader_weight={self.leader_weight}, "
            f"gain={self.gain}, timeout={self.timeout})"
        )


def _blend(own: LeaderEstimate, fresh, beta: float, t: float) -> LeaderEstimate:
    """own + beta (weighted mean of the fresh sources - own), headings modulo 2 pi about own's
    (in floats: five numbers are cheaper than an array, and the arithmetic is the same)."""
    total = sum(w for _, w in fresh)
    base = (own.x, own.y, own.heading, own.v, own.omega)
    mean = [0.0] * 5
    for source, w in fresh:
        share = w / total
        delta = [s - o for s, o in zip((source.x, source.y, source.heading, source.v, source.omega), base)]
        delta[2] = math.remainder(delta[2], 2.0 * math.pi)
        mean = [m + share * d for m, d in zip(mean, delta)]
    x, y, heading, v, omega = (float(b + beta * m) for b, m in zip(base, mean))
    return LeaderEstimate(x, y, heading, v, omega, t)


def iteration_matrix(L, M, gain: float, period: float) -> np.ndarray:
    """I - B D^-1 (L + M): the observer's (v, omega) iteration over one period with every source
    fresh (module docstring); its spectral radius is < 1 iff L + M has a spanning tree from the
    leader."""
    L = np.asarray(L, dtype=float)
    M = np.asarray(M, dtype=float)
    M = np.diag(M) if M.ndim == 1 else M
    degree = np.diag(L) + np.diag(M)
    beta = 1.0 - np.exp(-gain * period * degree)
    return np.eye(len(L)) - (beta / degree)[:, None] * (L + M)
