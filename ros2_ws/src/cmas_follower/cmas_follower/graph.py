"""The followers' communication graph and its matrices (Section 2.1 of the paper; ROS-free).

Followers are numbered in the order given; the leader is the extra node r_0, heard through the
leader weights m_i and never listed as a follower.

- W = [a_ij], a_ij > 0 when follower i hears follower j (the edge (r_j, r_i)), a_ii = 0;
- D = diag(d_i), d_i = sum_j a_ij (weighted in-degree); L = D - W;
- M = diag(m_i), m_i > 0 when follower i hears the leader.

Leader-follower consensus (eqs. (33)-(34)) converges iff L + M is nonsingular, i.e. iff every
follower has a directed path from the leader (a spanning tree rooted at the leader); then all
eigenvalues of L + M have positive real parts. :meth:`CommunicationGraph.check_leader_reachable`
refuses a graph without one and names the followers left out.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from cmas_common.fields import Fields

__all__ = ["CommunicationGraph", "GraphError"]

AgentId = Hashable


class GraphError(ValueError):
    """A graph that cannot be used: bad structure or followers the leader cannot reach."""


class CommunicationGraph:
    """Who hears whom among N followers, with weights.

    Parameters
    ----------
    followers : the N follower ids (ints or strings), in matrix order.
    adjacency : (N, N) array W, ``adjacency[i, j] = a_ij`` >= 0 (i hears j), zero diagonal.
    leader_weights : (N,) array of m_i >= 0.

    The constructor checks the structure only; builders :meth:`from_edges` and
    :meth:`from_config` also require a path from the leader unless told otherwise.
    """

    def __init__(self, followers: Sequence[AgentId], adjacency, leader_weights):
        self.followers = tuple(followers)
        for agent in self.followers:
            _check_id(agent)
        if len(self.followers) == 0:
            raise GraphError("followers: expected at least one follower")
        duplicates = sorted({str(a) for a in self.followers if self.followers.count(a) > 1})
        if duplicates:
            raise GraphError(f"followers: duplicate id(s) {duplicates}")
        n = len(self.followers)
        W = np.array(adjacency, dtype=float)
        m = np.array(leader_weights, dtype=float)
        if W.shape != (n, n):
            raise GraphError(f"adjacency: expected shape ({n}, {n}), got {W.shape}")
        if m.shape != (n,):
            raise GraphError(f"leader_weights: expected shape ({n},), got {m.shape}")
        for name, values in (("adjacency", W), ("leader_weights", m)):
            if not np.all(np.isfinite(values)) or np.any(values < 0):
                raise GraphError(f"{name}: weights must be finite and >= 0")
        loops = [self.followers[i] for i in range(n) if W[i, i] != 0]
        if loops:
            raise GraphError(f"adjacency: self loop at {loops} (a follower cannot hear itself)")
        self._index = {agent: i for i, agent in enumerate(self.followers)}
        self._W = W
        self._m = m

    # -- the matrices of Section 2.1 ---------------------------------------------------------

    @property
    def W(self) -> np.ndarray:
        """Adjacency matrix [a_ij] (row i: whom follower i hears)."""
        return self._W.copy()

    @property
    def D(self) -> np.ndarray:
        """Diagonal in-degree matrix, d_i = sum_j a_ij."""
        return np.diag(self._W.sum(axis=1))

    @property
    def L(self) -> np.ndarray:
        """Laplacian D - W."""
        return self.D - self._W

    @property
    def M(self) -> np.ndarray:
        """Leader adjacency diag(m_i)."""
        return np.diag(self._m)

    @property
    def L_plus_M(self) -> np.ndarray:
        """L + M, the matrix of the consensus dynamics (33)-(34)."""
        return self.L + self.M

    # -- one follower's view -----------------------------------------------------------------

    def index(self, agent: AgentId) -> int:
        """Row of ``agent`` in the matrices (0-based)."""
        try:
            return self._index[agent]
        except KeyError:
            raise GraphError(f"unknown follower {agent!r} (followers: {list(self.followers)})") from None

    def in_neighbours(self, agent: AgentId) -> dict[AgentId, float]:
        """The followers ``agent`` hears, with their weights: {j: a_ij}."""
        row = self._W[self.index(agent)]
        return {self.followers[j]: float(row[j]) for j in np.nonzero(row)[0]}

    def leader_weight(self, agent: AgentId) -> float:
        """m_i of ``agent`` (0 when it does not hear the leader)."""
        return float(self._m[self.index(agent)])

    # -- reachability ------------------------------------------------------------------------

    def unreachable_followers(self) -> list[AgentId]:
        """Followers without a directed path from the leader, in follower order."""
        reached = np.asarray(self._m > 0)
        queue = deque(np.nonzero(reached)[0])
        while queue:
            j = queue.popleft()
            for i in np.nonzero(self._W[:, j])[0]:  # i hears j
                if not reached[i]:
                    reached[i] = True
                    queue.append(i)
        return [self.followers[i] for i in range(len(self.followers)) if not reached[i]]

    def check_leader_reachable(self) -> None:
        """Raise :class:`GraphError` unless every follower has a path from the leader."""
        missing = self.unreachable_followers()
        if missing:
            raise GraphError(
                f"no path from the leader to follower(s) {missing}: they would never learn the "
                f"leader's heading and speed (L + M is singular). Give each of them, or one "
                f"follower they hear, a leader weight or a neighbour that hears the leader"
            )

    # -- builders ----------------------------------------------------------------------------

    @classmethod
    def from_edges(
        cls,
        followers: Sequence[AgentId],
        edges: Iterable[tuple[AgentId, AgentId, float]] = (),
        leader_weights: Mapping[AgentId, float] | None = None,
        require_leader_path: bool = True,
    ) -> CommunicationGraph:
        """Build from edges (i, j, a_ij) meaning "follower i hears follower j with weight a_ij"
        and a mapping {i: m_i} for the followers that hear the leader."""
        followers = tuple(followers)
        index = {agent: k for k, agent in enumerate(followers)}
        n = len(followers)
        W = np.zeros((n, n))
        m = np.zeros(n)
        for edge in edges:
            try:
                receiver, sender, weight = edge
            except (TypeError, ValueError):
                raise GraphError(f"edges: expected (receiver, sender, weight), got {edge!r}") from None
            where = f"edge {receiver!r} hears {sender!r}"
            i, j = _known(index, receiver, where), _known(index, sender, where)
            if i == j:
                raise GraphError(f"{where}: self loop (a follower cannot hear itself)")
            if W[i, j] != 0:
                raise GraphError(f"{where}: given twice")
            W[i, j] = Fields("", "", {where: weight}, error=GraphError).number(where, nonnegative=True)
        weights = Fields("", "leader_weights", leader_weights or {}, error=GraphError)
        for agent in weights.data:
            m[_known(index, agent, f"leader weight of {agent!r}")] = weights.number(agent, nonnegative=True)
        graph = cls(followers, W, m)
        if require_leader_path:
            graph.check_leader_reachable()
        return graph

    @classmethod
    def from_config(
        cls, config: Mapping[AgentId, Mapping[str, Any]], where: str = "graph", require_leader_path: bool = True
    ) -> CommunicationGraph:
        """Build from a per-follower mapping, the form a scenario file or a follower node holds::

            {follower_1: {leader_weight: 1.0},
             follower_3: {neighbours: {follower_1: 1.0}},   # follower_3 hears follower_1
             ...}

        ``leader_weight`` (m_i, default 0) and ``neighbours`` ({j: a_ij}, default none) are the
        only keys. Errors name the field, e.g. ``graph.follower_3.neighbours: unknown agent
        'follower_9'``.
        """
        if not isinstance(config, Mapping) or not config:
            raise GraphError(
                f"{where}: expected a non-empty mapping of follower id to {{leader_weight, neighbours}}, got {config!r}"
            )
        followers = tuple(config)
        edges, leader_weights = [], {}
        top = Fields("", where, config, error=GraphError)
        for agent in config:
            _check_id(agent, f"{where}")
            entry = top.mapping(agent, {}, allowed=("leader_weight", "neighbours"))
            leader_weights[agent] = entry.number("leader_weight", 0.0, nonnegative=True)
            neighbours = entry.mapping("neighbours", {})
            for sender in neighbours.data:
                if sender not in config:
                    neighbours.fail(
                        "",
                        f"unknown agent {sender!r} (followers: {list(followers)}; the leader is "
                        f"heard through leader_weight)",
                    )
                if sender == agent:
                    neighbours.fail("", "self loop (a follower cannot hear itself)")
                edges.append((agent, sender, neighbours.number(sender, nonnegative=True)))
        return cls.from_edges(followers, edges, leader_weights, require_leader_path)

    @classmethod
    def paper_fig4(cls, ids: Sequence[AgentId] | None = None) -> CommunicationGraph:
        """The graph of the paper's Fig. 4 as its text describes it, unit weights: followers 1 and
        2 hear the leader, 3 and 4 hear 1, 5 hears 2. ``ids`` names the five followers
        (default ``follower_1`` ... ``follower_5``)."""
        f = tuple(ids) if ids is not None else tuple(f"follower_{k}" for k in range(1, 6))
        if len(f) != 5:
            raise GraphError(f"ids: Fig. 4 has five followers, got {len(f)}")
        return cls.from_edges(f, [(f[2], f[0], 1.0), (f[3], f[0], 1.0), (f[4], f[1], 1.0)], {f[0]: 1.0, f[1]: 1.0})

    def __repr__(self) -> str:
        edges = [(self.followers[i], self.followers[j], float(self._W[i, j])) for i, j in zip(*np.nonzero(self._W))]
        leader = {a: float(w) for a, w in zip(self.followers, self._m) if w}
        return f"CommunicationGraph(followers={list(self.followers)}, edges={edges}, leader_weights={leader})"


def _check_id(agent: Any, where: str = "followers") -> None:
    if isinstance(agent, bool) or not isinstance(agent, (int, str, np.integer)):
        raise GraphError(f"{where}: follower ids must be integers or strings, got {agent!r}")


def _known(index: Mapping[AgentId, int], agent: AgentId, where: str) -> int:
    if agent not in index:
        raise GraphError(f"{where}: unknown agent {agent!r} (followers: {list(index)})")
    return index[agent]
