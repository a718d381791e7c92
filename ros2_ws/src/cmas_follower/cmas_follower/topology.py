"""Switching topologies: a time schedule of follower graphs (ROS-free).

A :class:`GraphSchedule` holds the graphs a team switches between at given simulated times: the
scenario's own graph (its ``followers`` entries) is in force from t = 0, each scheduled graph from
its start ``at`` until the next one's. Graph k is in force on [s_k, s_{k+1}) (s_0 = 0); a
follower applies the graph in force at each decision's simulated time t (:meth:`active`,
:meth:`FollowerSchedule.index`; a start is reached at t >= s_k - 1e-9 s, so a stamp rounded a hair
below the switch still switches). Its speed state v_i carries over a switch
(:meth:`cmas_follower.consensus.FollowerConsensus.reweight`). Every graph has the same followers.

**Validity**, checked over the mission [0, D) when the schedule is built, one of:

- *each graph valid alone* (no ``window``): in every graph every follower has a directed path
  from the leader (:meth:`CommunicationGraph.unreachable_followers`), so L + M is nonsingular at
  every instant; a graph that is not is refused, named (``graph_schedule.graphs[1]: ...``);
- *jointly connected* (``window`` w, s): in the union of the graphs in force during every window
  [t, t + w) of the mission, every follower has a path from the leader: the standard condition
  under which switching leader-follower consensus converges (Jadbabaie, Lin and Morse 2003; Ni and
  Cheng 2010), though no graph need be connected alone. A window whose union leaves a follower
  out is refused, named with the graphs it holds.

Only the windows starting at a switch need checking: for t in [s_k, s_{k+1}) the window
[t, t + w) holds graph k and every later graph starting before t + w, a superset of what the window
from s_k holds. So the windows checked are [s_k, s_k + w) for every s_k <= D - w, and [0, D) when
the mission is shorter than a window. A graph starting exactly at a window's end is not counted
(the check errs on the safe side of rounding). The followers decide at sampled instants: each graph
must last at least one control period (``period``), so that a decision applies every graph; a
window then holds at least the decisions of the graphs it covers in full.

A follower **cut off** by the graph in force (no neighbour, no leader weight: possible only in a
jointly connected schedule, and for less than a window, since each window's union gives it a
source) *holds*: both rates of eq. (30) are 0, so it keeps its speed state v_i and turns at
omega = 0, i.e. drives straight on at its last agreed speed and heading, healthy, until a graph
gives it a source again. It never stops: a zero speed would be what its own followers hear.

:meth:`GraphSchedule.sources_of` is the union of the sources a follower hears over the schedule
(its node subscribes to each once); :meth:`GraphSchedule.follower` is its own view
(:class:`FollowerSchedule`), which travels to its node as flat ROS parameters
(:meth:`FollowerSchedule.parameters`, read back by :meth:`FollowerSchedule.from_parameters`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmas_common.fields import Fields
from cmas_follower.graph import CommunicationGraph, GraphError

__all__ = ["TIME_TOLERANCE", "FollowerSchedule", "GraphSchedule"]

AgentId = Hashable

#: s: a decision at t >= s_k - TIME_TOLERANCE applies graph k (stamps are nanoseconds; a switch
#: time given in a file may sit a rounding below or above a control instant).
TIME_TOLERANCE = 1e-9


def _times(starts: Sequence[float]) -> str:
    """``0, 4, 8`` (at most six, the middle ones left out)."""
    shown = [f"{s:g}" for s in starts]
    if len(shown) > 6:
        shown = shown[:3] + ["...", *shown[-2:]]
    return ", ".join(shown)


def _sources(neighbours: Mapping[Any, float], leader_weight: float, leader: Any) -> list[Any]:
    """What one graph makes a follower hear, in its node's order: the neighbours, then the leader."""
    return list(neighbours) + ([leader] if leader_weight > 0 else [])


@dataclass(frozen=True)
class FollowerSchedule:
    """One follower's side of a :class:`GraphSchedule`: the starts (``starts[0]`` = 0) and, per
    graph, its neighbour weights {j: a_ij} and leader weight m_i; ``leader`` is the leader's id
    among its sources."""

    starts: tuple[float, ...]
    neighbour_weights: tuple[dict[str, float], ...]
    leader_weights: tuple[float, ...]
    leader: str = "leader"

    def index(self, t: float) -> int:
        """The graph in force at simulated time ``t`` (0 before the first switch)."""
        return max(0, bisect.bisect_right(self.starts, float(t) + TIME_TOLERANCE) - 1)

    def weights(self, k: int) -> tuple[dict[Any, float], float]:
        """Graph k's (neighbour weights, leader weight) for this follower."""
        return dict(self.neighbour_weights[k]), self.leader_weights[k]

    def hears(self, k: int) -> str:
        """Graph k as a follower's log says it: ``follower_2 (1), leader (0.5)`` or ``nobody``."""
        neighbours, m = self.weights(k)
        heard = [f"{j} ({w:g})" for j, w in neighbours.items()] + ([f"{self.leader} ({m:g})"] if m > 0 else [])
        return ", ".join(heard) or "nobody (cut off: holds its speed and heading)"

    @property
    def sources(self) -> list[str]:
        """Every source heard over the schedule, once, in order of first appearance."""
        out: list[str] = []
        for neighbours, m in zip(self.neighbour_weights, self.leader_weights):
            out += [s for s in _sources(neighbours, m, self.leader) if s not in out]
        return out

    def parameters(self) -> dict[str, Any]:
        """The ROS parameters ``graph_schedule.*`` of the follower's node (flat arrays; the graph
        from t = 0 is its ``leader_weight`` / ``neighbours`` / ``neighbour_weights``):
        ``times`` (the starts s_1, s_2, ...), ``sources`` (:attr:`sources`, the leader under its
        id) and ``weights``, row k - 1 = graph k's weight of each source (a_ij, or m_i in the
        leader's column; 0: not heard), rows concatenated."""
        sources = self.sources
        weights: list[float] = []
        for neighbours, m in zip(self.neighbour_weights[1:], self.leader_weights[1:]):
            weights += [float(m) if s == self.leader else float(neighbours.get(s, 0.0)) for s in sources]
        return {"times": [float(s) for s in self.starts[1:]], "sources": sources, "weights": weights}

    @classmethod
    def from_parameters(
        cls,
        values: Mapping[str, Any],
        neighbours: Mapping[str, float],
        leader_weight: float,
        leader: str,
        where: str = "graph_schedule",
    ) -> FollowerSchedule:
        """Read :meth:`parameters` back, with the graph from t = 0 given (``neighbours``,
        ``leader_weight``); a bad value is a ``FieldError`` naming the parameter."""
        data = {
            k: v.tolist() if hasattr(v, "tolist") else list(v) if isinstance(v, tuple) else v for k, v in values.items()
        }
        top = Fields("", where, data, allowed=("times", "sources", "weights"), required=("times", "sources"))
        times = top.get("times")
        if not isinstance(times, list) or not times:
            top.fail("times", f"expected a non-empty list of switch times (s), got {times!r}")
        sources = top.strings("sources", nonempty=True)
        for i, t in enumerate(times):
            entry = Fields("", where, {f"times[{i}]": t})
            start = entry.number(f"times[{i}]", positive=True)
            if i and start <= times[i - 1]:
                entry.fail(f"times[{i}]", f"expected times in increasing order (after {times[i - 1]:g}), got {start:g}")
        if len(set(sources)) != len(sources) or not all(sources):
            top.fail("sources", f"expected distinct, non-empty ids, got {sources}")
        flat = top.get("weights", [])
        if not isinstance(flat, list):
            top.fail("weights", f"expected a list of numbers, got {flat!r}")
        if len(flat) != len(times) * len(sources):
            top.fail(
                "weights",
                f"expected {len(times)} x {len(sources)} = {len(times) * len(sources)} weights (one per switch time "
                f"and source), got {len(flat)}",
            )
        table = Fields("", where, {f"weights[{i}]": w for i, w in enumerate(flat)})
        rows = np.array([table.number(f"weights[{i}]", nonnegative=True) for i in range(len(flat))]).reshape(
            len(times), len(sources)
        )
        initial = {str(j): float(w) for j, w in neighbours.items()}
        graphs = [initial]
        ms = [float(leader_weight)]
        for row in rows:
            graphs.append({s: float(w) for s, w in zip(sources, row) if s != leader and w > 0})
            ms.append(next((float(w) for s, w in zip(sources, row) if s == leader), 0.0))
        return cls((0.0, *map(float, times)), tuple(graphs), tuple(ms), leader)


class GraphSchedule:
    """A time schedule of :class:`~cmas_follower.graph.CommunicationGraph` s (see the module).

    Parameters
    ----------
    initial : the graph in force from t = 0 (the scenario's own).
    entries : (start s, graph) pairs, starts > 0 and increasing; every graph with ``initial``'s
        followers, in the same order.
    window : s; None: every graph must be valid alone; else the union over every window must be.
    duration : s, the mission [0, D) the schedule is checked over (inf: after the last switch, its
        graph stays in force).
    period : s, the control period: every graph must be in force at least that long (0: no check).
    leader : the leader's id, as a follower's sources name it.
    where : the schedule's name in errors; entry i is ``<where>.graphs[i]``, the initial graph
        ``initial_name``.

    Raises :class:`GraphError` naming the entry or the window when the schedule is not valid.
    """

    def __init__(
        self,
        initial: CommunicationGraph,
        entries: Sequence[tuple[float, CommunicationGraph]],
        *,
        window: float | None = None,
        duration: float = math.inf,
        period: float = 0.0,
        leader: str = "leader",
        where: str = "graph_schedule",
        initial_name: str = "followers",
    ):
        self.where, self.leader = where, leader
        self.names = [initial_name] + [f"{where}.graphs[{i}]" for i in range(len(entries))]
        if not entries:
            raise GraphError(f"{where}.graphs: expected at least one graph (the followers' own is in force from t = 0)")
        if window is not None and not (math.isfinite(window) and window > 0):
            raise GraphError(f"{where}.window: expected a positive number of s, got {window!r}")
        self.window = None if window is None else float(window)
        self.duration = float(duration)
        self.starts: tuple[float, ...] = (0.0, *(float(s) for s, _ in entries))
        self.graphs: tuple[CommunicationGraph, ...] = (initial, *(g for _, g in entries))
        for k in range(1, len(self.starts)):
            name, start, before = self.names[k], self.starts[k], self.starts[k - 1]
            previous = "t = 0" if k == 1 else f"{self.names[k - 1]}.at = {before:g} s"
            if not (math.isfinite(start) and start > before):
                raise GraphError(f"{name}.at: expected times in increasing order (after {previous}), got {start:g}")
            if start - before < period - TIME_TOLERANCE:
                raise GraphError(
                    f"{name}.at: expected at least one control period ({period:g} s) after {previous}, got "
                    f"{start:g} s: a graph in force for less could be applied by no decision"
                )
            if start >= self.duration:
                raise GraphError(
                    f"{name}.at: expected a time within the mission (duration {self.duration:g} s), got {start:g}: "
                    "the graph would never be in force"
                )
            if self.graphs[k].followers != initial.followers:
                raise GraphError(
                    f"{name}: expected the followers {list(initial.followers)}, got {list(self.graphs[k].followers)}"
                )
        self.unreachable = [g.unreachable_followers() for g in self.graphs]
        if self.window is None:
            for name, missing in zip(self.names, self.unreachable):
                if missing:
                    raise GraphError(
                        f"{name}: no path from the leader to follower(s) {missing} (L + M is singular while it is in "
                        f"force): every graph of a schedule must be valid alone, or give {where}.window (s) for a "
                        "schedule whose graphs are connected jointly over every window"
                    )
        else:
            self.check_joint(self.duration)

    # -- the graph in force ----------------------------------------------------------------------
    def index(self, t: float) -> int:
        """The graph in force at simulated time ``t`` (0 before the first switch)."""
        return max(0, bisect.bisect_right(self.starts, float(t) + TIME_TOLERANCE) - 1)

    def active(self, t: float) -> CommunicationGraph:
        """The graph in force at simulated time ``t``."""
        return self.graphs[self.index(t)]

    @property
    def followers(self) -> tuple[AgentId, ...]:
        return self.graphs[0].followers

    # -- joint connectivity ------------------------------------------------------------------------
    def check_joint(self, duration: float) -> None:
        """Raise :class:`GraphError` naming the first window of a mission of ``duration`` s whose
        union of graphs leaves a follower without a path from the leader (a schedule with a
        ``window`` only; e.g. for a run longer than the mission it was built for)."""
        for start, end, members in self.windows(duration):
            missing = self.union(members).unreachable_followers()
            if missing:
                held = ", ".join(f"{self.names[k]} (from {self.starts[k]:g} s)" for k in members)
                raise GraphError(
                    f"{self.where}.window: over [{start:g}, {end:g}) s the union of the graphs in force ({held}) "
                    f"leaves follower(s) {missing} without a path from the leader: the schedule is not jointly "
                    f"connected over every {self.window:g} s window"
                )

    def windows(self, duration: float | None = None) -> list[tuple[float, float, list[int]]]:
        """The windows the joint check covers over a mission of ``duration`` s (None: the
        schedule's): (start, end, the graphs in force during it)."""
        if self.window is None:
            raise GraphError(f"{self.where}.window: not given (every graph is valid alone)")
        w, end_of_mission = self.window, self.duration if duration is None else float(duration)
        out = []
        for k, start in enumerate(self.starts):
            if k and start > end_of_mission - w + TIME_TOLERANCE:
                break
            end = min(start + w, end_of_mission)
            members = [j for j in range(k, len(self.starts)) if j == k or self.starts[j] < end - TIME_TOLERANCE]
            out.append((start, end, members))
        return out

    def union(self, members: Sequence[int]) -> CommunicationGraph:
        """The union of graphs ``members``: an edge wherever one of them has it (weights summed)."""
        W = sum(self.graphs[k].W for k in members)
        m = sum(np.diag(self.graphs[k].M) for k in members)
        return CommunicationGraph(self.followers, W, m)

    @property
    def each_connected(self) -> bool:
        """Whether every graph is valid alone."""
        return not any(self.unreachable)

    def describe(self) -> str:
        """One line for a run's log: ``graph schedule: 3 graphs (from 0, 4, 8 s), each connected``."""
        head = f"graph schedule: {len(self.graphs)} graphs (from {_times(self.starts)} s)"
        if self.each_connected:
            return f"{head}, each connected"
        alone = sum(1 for missing in self.unreachable if missing)
        return (
            f"{head}, jointly connected over every {self.window:g} s window ({alone} of them not connected alone; "
            "a follower cut off holds its speed and heading)"
        )

    # -- what each follower needs ------------------------------------------------------------------
    def sources_of(self, follower: AgentId) -> list[AgentId]:
        """Every robot ``follower`` hears in some graph, once (neighbours then the leader, graph by
        graph, in order of first appearance): what its node subscribes to."""
        out: list[AgentId] = []
        for g in self.graphs:
            out += [
                s for s in _sources(g.in_neighbours(follower), g.leader_weight(follower), self.leader) if s not in out
            ]
        return out

    def edges(self) -> list[tuple[AgentId, AgentId]]:
        """Every edge source -> follower of some graph, once: the state messages the schedule uses."""
        out: list[tuple[AgentId, AgentId]] = []
        for g in self.graphs:
            for f in g.followers:
                for s in ([self.leader] if g.leader_weight(f) > 0 else []) + list(g.in_neighbours(f)):
                    if (s, f) not in out:
                        out.append((s, f))
        return out

    def follower(self, follower: AgentId) -> FollowerSchedule:
        """``follower``'s own view of the schedule."""
        return FollowerSchedule(
            self.starts,
            tuple({str(j): w for j, w in g.in_neighbours(follower).items()} for g in self.graphs),
            tuple(g.leader_weight(follower) for g in self.graphs),
            str(self.leader),
        )

    # -- from a file -------------------------------------------------------------------------------
    @classmethod
    def from_fields(
        cls,
        fields: Fields,
        initial: CommunicationGraph,
        *,
        duration: float = math.inf,
        period: float = 0.0,
        leader: str = "leader",
    ) -> GraphSchedule:
        """The section ``graph_schedule`` of a scenario::

            graph_schedule:
              window: 2.0               # optional, s: jointly connected over every window
              graphs:
                - at: 4.0               # s (simulated), increasing
                  followers:            # every follower, as in the followers' entries
                    follower_1: {leader_weight: 1.0}
                    follower_3: {neighbours: {follower_2: 1.0}}
                    follower_4: {}      # hears nobody while this graph is in force
                    ...

        Errors are ``fields.error`` naming the source and the field."""
        prefix = f"{fields.source}: " if fields.source else ""
        fields.expect_keys(("window", "graphs"), required=("graphs",))
        window = fields.number("window", None, positive=True, allow_none=True)
        entries = []
        followers = [str(f) for f in initial.followers]
        items = fields.mappings("graphs", allowed=("at", "followers"), required=("at", "followers"))
        if not items:
            fields.fail("graphs", "expected at least one graph (the followers' own is in force from t = 0)")
        before = 0.0
        for i, entry in enumerate(items):
            at = entry.number("at", positive=True)
            if i and at <= before:
                entry.fail(
                    "at", f"expected times in increasing order (after graphs[{i - 1}].at = {before:g} s), got {at:g}"
                )
            before = at
            listed = entry.mapping("followers")
            for key in listed.data:
                if key not in followers:
                    listed.unknown(key, followers, kind="follower")
            missing = [f for f in followers if f not in listed.data]
            if missing:
                listed.fail(
                    "",
                    f"missing follower(s) {', '.join(missing)}: every graph lists every follower "
                    "({} for one that hears nobody)",
                )
            try:
                graph = CommunicationGraph.from_config(
                    {f: listed.data[f] if listed.data[f] is not None else {} for f in followers},
                    where=listed.where,
                    require_leader_path=False,
                )
            except GraphError as exc:
                raise fields.error(f"{prefix}{exc}") from None
            entries.append((at, graph))
        try:
            return cls(
                initial, entries, window=window, duration=duration, period=period, leader=leader, where=fields.where
            )
        except GraphError as exc:
            raise fields.error(f"{prefix}{exc}") from None

    def __repr__(self) -> str:
        return f"GraphSchedule(starts={list(self.starts)}, window={self.window}, duration={self.duration})"
