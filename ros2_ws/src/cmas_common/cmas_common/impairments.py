"""Network impairments of the graph's messages: delay, loss, duplication, seeded (ROS-free).

A scenario's ``network:`` section (:class:`NetworkSpec`) gives each edge j -> i of the graph (the
leader's state to the followers that hear it included) a :class:`ChannelSpec`: a delay model, a
loss model and a duplication probability. The receiving node applies it in its inbound layer, on
the real DDS path, and an offline simulator applies the very same functions, seeded the same way.

**Time is simulated time.** A state stamped ``s`` that reaches follower i on edge j -> i and is
not lost gets the release time ``s + delay``. At each decision at time ``t`` the follower applies
every queued message whose release time is ``<= t`` (within :data:`RELEASE_TOLERANCE`, so that
``s + 0.1`` still counts as ``t`` when the stamps' nanoseconds say it is), in release order (ties:
arrival order), each overwriting the last state heard from its source; then it decides as without
impairments (``cmas_follower.consensus.follower_decision``). A late old message therefore can
overwrite a newer one: that is reordering, and it happens only where delays make it happen. The
age of what a follower holds is ``t - stamp`` >= the delay, so the scenario's
``safety.neighbour_timeout`` must exceed the largest delay of any edge (the scenario refuses
otherwise, naming both values); a run of lost messages longer than the timeout stops the follower
as a silent neighbour does.

**Fates.** What befalls each message (its delay, its loss, its duplication) is drawn from its
edge's own seeded random stream (:mod:`cmas_common.fates`), the same in a node and offline.

**Silence** (a scenario's ``faults:`` entry ``{silence: {from: j, to: i}, start, end}``): the
channel's ``silence`` windows [start, end) (simulated s). A message whose stamp falls in one is
dropped after its draws (it still consumes its row, so the fates of every other message are those
of the stream), counted as ``silenced``, not as ``dropped`` (the loss model's): ``offered`` =
``delivered`` + ``dropped`` + ``silenced`` (:func:`silenced`, used by the offline simulator too).

No ``network:`` section means no impairment: a follower then takes states as they arrive, as it
always did.

**What the network did** is recorded: each follower publishes, on its ``diagnostics`` topic
(:data:`DIAGNOSTICS_TOPIC`, diagnostic_msgs/DiagnosticArray, the ROS type for a component's
counters), one status per inbound edge whose key/value pairs are :func:`report_values` of the
edge's :meth:`EdgeChannel.stats` (cumulative, every second of simulated time and at the end), so
the bag holds them; :func:`report_from_values` reads them back.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cmas_common.fates import DRAWS_PER_MESSAGE, fates, gilbert_elliott_stationary_loss, stream_seed
from cmas_common.fields import Fields

__all__ = [
    "CHANNEL_KEYS",
    "ActuatorDisturbance",
    "disturb_command",
    "DIAGNOSTICS_TOPIC",
    "DELAY_MODELS",
    "LOSS_MODELS",
    "RELEASE_TOLERANCE",
    "ChannelSpec",
    "Delay",
    "EdgeChannel",
    "Inbox",
    "Loss",
    "NetworkSpec",
    "ReleaseQueue",
    "channels_from_parameters",
    "report_from_values",
    "report_values",
    "silenced",
    "least_neighbour_timeout",
]

DELAY_MODELS = ("none", "fixed", "uniform")
LOSS_MODELS = ("none", "bernoulli", "gilbert_elliott")
#: The keys of one channel in a scenario (``network.default``, an entry of ``network.edges``).
CHANNEL_KEYS = ("delay", "loss", "duplicate")
#: A release time this close above a decision's time counts as due (stamps are whole nanoseconds).
RELEASE_TOLERANCE = 1e-9
#: The topic (relative to a follower's namespace) of its per-edge channel reports.
DIAGNOSTICS_TOPIC = "diagnostics"
#: The largest seed (a ROS integer parameter is a signed 64-bit number).
MAX_SEED = 2**63 - 1


# -- specifications ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Delay:
    """A delay model: ``none``, ``fixed`` (``value`` s) or ``uniform`` (``low``..``high`` s)."""

    model: str = "none"
    value: float = 0.0
    low: float = 0.0
    high: float = 0.0

    @property
    def max(self) -> float:
        """The largest delay the model gives (s)."""
        return {"none": 0.0, "fixed": self.value, "uniform": self.high}[self.model]

    def as_dict(self) -> dict[str, Any]:
        keys = {"none": (), "fixed": ("value",), "uniform": ("low", "high")}[self.model]
        return {"model": self.model, **{k: float(getattr(self, k)) for k in keys}}

    @classmethod
    def from_fields(cls, fields: Fields) -> Delay:
        model = fields.text("model", choices=DELAY_MODELS)
        keys = {"none": (), "fixed": ("value",), "uniform": ("low", "high")}[model]
        fields.expect_keys(("model", *keys), required=keys)
        values = {k: fields.number(k, nonnegative=True) for k in keys}
        if model == "uniform" and values["low"] > values["high"]:
            fields.fail("high", f"expected high >= low ({values['low']:g} s), got {values['high']:g}")
        return cls(model, **values)


@dataclass(frozen=True)
class Loss:
    """A loss model: ``none``, ``bernoulli`` (``p``) or ``gilbert_elliott`` (``p_good_to_bad``,
    ``p_bad_to_good``, ``loss_in_good``, ``loss_in_bad``); probabilities per message."""

    model: str = "none"
    p: float = 0.0
    p_good_to_bad: float = 0.0
    p_bad_to_good: float = 0.0
    loss_in_good: float = 0.0
    loss_in_bad: float = 0.0

    _KEYS = {
        "none": (),
        "bernoulli": ("p",),
        "gilbert_elliott": ("p_good_to_bad", "p_bad_to_good", "loss_in_good", "loss_in_bad"),
    }

    @property
    def mean(self) -> float:
        """The long-run share of messages lost (the stationary rate of Gilbert–Elliott)."""
        if self.model == "bernoulli":
            return self.p
        if self.model == "gilbert_elliott":
            return float(
                gilbert_elliott_stationary_loss(
                    self.p_good_to_bad, self.p_bad_to_good, self.loss_in_good, self.loss_in_bad
                )
            )
        return 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"model": self.model, **{k: float(getattr(self, k)) for k in self._KEYS[self.model]}}

    @classmethod
    def from_fields(cls, fields: Fields) -> Loss:
        model = fields.text("model", choices=LOSS_MODELS)
        keys = cls._KEYS[model]
        fields.expect_keys(("model", *keys), required=keys)
        return cls(model, **{k: _probability(fields, k) for k in keys})


@dataclass(frozen=True)
class ChannelSpec:
    """What one edge does to the messages it carries: a :class:`Delay`, a :class:`Loss` and the
    probability ``duplicate`` that a delivered message comes twice."""

    delay: Delay = field(default_factory=Delay)
    loss: Loss = field(default_factory=Loss)
    duplicate: float = 0.0
    #: windows [start, end) (simulated s) in which the edge's messages are dropped (a silence fault)
    silence: tuple[tuple[float, float], ...] = ()

    @property
    def ideal(self) -> bool:
        """No delay, no loss, no duplication, no silence."""
        loss = self.loss
        never_lost = loss.model == "none" or (loss.model == "bernoulli" and loss.p == 0.0)
        never_lost = never_lost or (loss.model == "gilbert_elliott" and loss.loss_in_good == loss.loss_in_bad == 0.0)
        return self.delay.max == 0.0 and never_lost and self.duplicate == 0.0 and not self.silence

    @property
    def max_delay(self) -> float:
        return self.delay.max

    def as_dict(self) -> dict[str, Any]:
        """The mapping :meth:`from_fields` reads (every key given; ``silence`` as a flat list
        ``[start, end, ...]``, a ROS double array, only when there is one)."""
        out: dict[str, Any] = {
            "delay": self.delay.as_dict(),
            "loss": self.loss.as_dict(),
            "duplicate": float(self.duplicate),
        }
        if self.silence:
            out["silence"] = [float(t) for window in self.silence for t in window]
        return out

    @classmethod
    def from_fields(
        cls, fields: Fields, base: ChannelSpec | None = None, also_allowed: Iterable[str] = ()
    ) -> ChannelSpec:
        """One channel from a mapping with the keys :data:`CHANNEL_KEYS` (and ``also_allowed``,
        read elsewhere): ``delay: {model: ..., ...}``, ``loss: {model: ..., ...}``, ``duplicate:
        p``. A key not given is ``base``'s (default: no impairment). Errors name the file and the
        field (``fields``' source and error class)."""
        fields.expect_keys((*CHANNEL_KEYS, *also_allowed))
        base = base or cls()
        delay = Delay.from_fields(fields.mapping("delay", required=("model",))) if "delay" in fields else base.delay
        loss = Loss.from_fields(fields.mapping("loss", required=("model",))) if "loss" in fields else base.loss
        duplicate = _probability(fields, "duplicate") if "duplicate" in fields else base.duplicate
        return cls(delay, loss, duplicate)


@dataclass(frozen=True)
class NetworkSpec:
    """A scenario's ``network:`` section: ``seed``, the ``default`` channel of every edge of the
    graph, and per-edge ``overrides`` {(source, target): channel}. ``graph_edges`` are the edges
    j -> i it was checked against (empty: not known)."""

    seed: int = 0
    default: ChannelSpec = field(default_factory=ChannelSpec)
    overrides: Mapping[tuple[str, str], ChannelSpec] = field(default_factory=dict)
    graph_edges: tuple[tuple[str, str], ...] = ()

    def channel(self, source: str, target: str) -> ChannelSpec:
        """The channel of the edge ``source`` -> ``target``."""
        return self.overrides.get((source, target), self.default)

    def max_delay(self) -> float:
        """The largest delay of any edge of the graph (of the default and overrides when the graph
        is not known)."""
        if self.graph_edges:
            return max(self.channel(s, t).max_delay for s, t in self.graph_edges)
        return max([self.default.max_delay] + [c.max_delay for c in self.overrides.values()])

    def sources_of(self, target: str) -> list[str]:
        """The sources ``target`` hears, in the graph's order."""
        return [s for s, t in self.graph_edges if t == target]

    def parameters(self, target: str, sources: Iterable[str]) -> dict[str, Any]:
        """The ROS parameters ``network.*`` of the node ``target`` hearing ``sources``:
        ``{"seed": ..., "from": {source: channel.as_dict()}}`` (read back by
        :func:`channels_from_parameters`)."""
        return {"seed": int(self.seed), "from": {s: self.channel(s, target).as_dict() for s in sources}}

    @classmethod
    def from_fields(cls, fields: Fields, graph_edges: Iterable[tuple[str, str]] | None = None) -> NetworkSpec:
        """The section ``network`` (keys ``seed``, ``default``, ``edges``). An override of an edge
        that is not in ``graph_edges`` (when given), or given twice, is an error naming it."""
        fields.expect_keys(("seed", "default", "edges"))
        seed = fields.integer("seed", 0, minimum=0, maximum=MAX_SEED)
        default = ChannelSpec.from_fields(fields.mapping("default", {}))
        edges = tuple(graph_edges) if graph_edges is not None else ()
        overrides: dict[tuple[str, str], ChannelSpec] = {}
        for entry in fields.mappings("edges", []):
            entry.expect_keys(("from", "to", *CHANNEL_KEYS), required=("from", "to"))
            key = (entry.text("from"), entry.text("to"))
            if graph_edges is not None and key not in edges:
                listed = ", ".join(f"{s} -> {t}" for s, t in edges)
                entry.fail("", f"{key[0]} -> {key[1]} is not an edge of the graph (edges: {listed})")
            if key in overrides:
                entry.fail("", f"{key[0]} -> {key[1]} is given twice")
            overrides[key] = ChannelSpec.from_fields(entry, default, also_allowed=("from", "to"))
        return cls(seed, default, overrides, edges)


def channels_from_parameters(values: Mapping[str, Any], where: str = "network") -> tuple[int, dict[str, ChannelSpec]]:
    """``(seed, {source: channel})`` from a node's parameters ``network.*`` as dotted names
    (``{"seed": 3, "from.leader.delay.model": "fixed", ...}``, as rclpy's prefix lookup gives
    them), or nested as :meth:`NetworkSpec.parameters` writes them. Bad values are
    ``FieldError``s naming the parameter."""
    nested: dict[str, Any] = {}
    for name, value in values.items():
        *parents, leaf = str(name).split(".")
        node = nested
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    top = Fields("", where, nested, allowed=("seed", "from"), required=("seed",))
    seed = top.integer("seed", minimum=0, maximum=MAX_SEED)
    sources = top.mapping("from", {})
    channels = {}
    for s in sources.data:
        entry = sources.mapping(s)
        spec = ChannelSpec.from_fields(entry, also_allowed=("silence",))
        if "silence" in entry:
            spec = replace(spec, silence=_windows(entry, "silence"))
        channels[str(s)] = spec
    return seed, channels


def _windows(fields: Fields, key: str) -> tuple[tuple[float, float], ...]:
    """A flat list ``[start, end, ...]`` (``ChannelSpec.as_dict``'s ``silence``) as windows."""
    values = fields.get(key)
    if not isinstance(values, (list, tuple)) or len(values) % 2:
        fields.fail(key, f"expected a flat list of [start, end) pairs (s), got {values!r}")
    try:
        flat = [float(v) for v in values]
    except (TypeError, ValueError):
        fields.fail(key, f"expected numbers, got {values!r}")
    windows = tuple((flat[k], flat[k + 1]) for k in range(0, len(flat), 2))
    if any(not (math.isfinite(a) and math.isfinite(b) and b > a) for a, b in windows):
        fields.fail(key, f"expected finite windows with end > start, got {values!r}")
    return windows


def silenced(windows: Iterable[tuple[float, float]], stamps) -> np.ndarray:
    """Whether each stamp (simulated s) falls in one of the silence ``windows`` [start, end)."""
    stamps = np.asarray(stamps, dtype=float)
    out = np.zeros(stamps.shape, dtype=bool)
    for start, end in windows:
        out |= (stamps >= start) & (stamps < end)
    return out


def _probability(fields: Fields, key: str) -> float:
    value = fields.number(key, nonnegative=True)
    if value > 1.0:
        fields.fail(key, f"expected a probability in [0, 1], got {fields.get(key)!r}")
    return value


# -- one edge, one message at a time -----------------------------------------------------------------
class EdgeChannel:
    """One edge's channel as a receiving node uses it: each :meth:`offer` consumes the next row of
    the edge's stream and calls :func:`fates` on it, so its fates are those of the vectorised
    functions on the whole stream."""

    def __init__(self, spec: ChannelSpec, seed: int, source: str, target: str, kind: str = "state"):
        self.spec, self.source, self.target, self.kind = spec, str(source), str(target), str(kind)
        self.rng = np.random.default_rng(stream_seed(seed, source, target, kind))
        self.bad = False  # the Gilbert–Elliott state after the last message
        self.offered = self.delivered = self.dropped = self.duplicated = self.silenced = 0
        self.delays: list[float] = []  # of the delivered messages (the originals)

    def offer(self, stamp: float) -> list[float]:
        """The release times (simulated s) of the message stamped ``stamp``: none if it is lost,
        one, or two if it is duplicated (the original's first, then the copy's)."""
        f = fates(self.spec, self.rng.random((1, DRAWS_PER_MESSAGE)), self.bad)
        self.bad = bool(f.bad[-1])
        self.offered += 1
        if self.spec.silence and silenced(self.spec.silence, stamp):  # after the draws: the stream stays aligned
            self.silenced += 1
            return []
        if not f.delivered[0]:
            self.dropped += 1
            return []
        self.delivered += 1
        delay = float(f.delay[0])
        self.delays.append(delay)
        releases = [stamp + delay]
        if f.duplicated[0]:
            self.duplicated += 1
            releases.append(stamp + float(f.copy_delay[0]))
        return releases

    def stats(self) -> dict[str, Any]:
        """``source``, ``target``, ``kind``, counts ``offered``, ``delivered`` (not lost),
        ``dropped``, ``duplicated`` (delivered twice), ``silenced`` (in a silence window), and the delivered messages' delay
        percentiles ``delay_p50`` / ``delay_p99`` (s; None before any is delivered)."""
        p50, p99 = (float(v) for v in np.percentile(self.delays, [50, 99])) if self.delays else (None, None)
        return {
            "source": self.source,
            "target": self.target,
            "kind": self.kind,
            "offered": self.offered,
            "delivered": self.delivered,
            "dropped": self.dropped,
            "duplicated": self.duplicated,
            "silenced": self.silenced,
            "delay_p50": p50,
            "delay_p99": p99,
        }


class ReleaseQueue:
    """Messages waiting for their release time: :meth:`push` what arrived, :meth:`due` what a
    decision at time ``t`` applies (release <= t + :data:`RELEASE_TOLERANCE`), in release order,
    ties in arrival order."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Any, Any]] = []
        self._arrivals = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, release: float, source: Any, payload: Any) -> None:
        heapq.heappush(self._heap, (float(release), self._arrivals, source, payload))
        self._arrivals += 1

    def due(self, t: float) -> list[tuple[Any, Any]]:
        """``(source, payload)`` of every message due at ``t``, removed from the queue."""
        out = []
        while self._heap and self._heap[0][0] <= t + RELEASE_TOLERANCE:
            _, _, source, payload = heapq.heappop(self._heap)
            out.append((source, payload))
        return out


class Inbox:
    """A receiving node's inbound layer: one :class:`EdgeChannel` per source it hears (``channels``:
    {source: spec}) and one :class:`ReleaseQueue`. :meth:`offer` what arrives, take :meth:`due`
    at each decision."""

    def __init__(self, channels: Mapping[str, ChannelSpec], seed: int, target: str, kind: str = "state"):
        self.target = str(target)
        self.edges = {str(s): EdgeChannel(spec, seed, s, target, kind) for s, spec in channels.items()}
        self.queue = ReleaseQueue()
        self.applied = dict.fromkeys(self.edges, 0)

    def offer(self, source: str, stamp: float, payload: Any) -> None:
        """A message from ``source`` stamped ``stamp`` arrived: queue it for its release time(s),
        or drop it."""
        for release in self.edges[source].offer(stamp):
            self.queue.push(release, source, payload)

    def due(self, t: float) -> list[tuple[str, Any]]:
        """``(source, payload)`` of every message released by ``t``, in release order."""
        out = self.queue.due(t)
        for source, _ in out:
            self.applied[source] += 1
        return out

    def stats(self) -> list[dict[str, Any]]:
        """Per edge: :meth:`EdgeChannel.stats` and ``applied``, the copies released into decisions
        so far (delivered + duplicated - those still queued)."""
        return [edge.stats() | {"applied": self.applied[s]} for s, edge in self.edges.items()]


def least_neighbour_timeout(max_delay: float, control_period: float) -> float:
    """The ``neighbour_timeout`` a follower's delays need to be exceeded: a state delayed by d is
    applied at the first decision at or after its release, so the newest one a follower holds is
    up to d plus one control period old even when nothing is lost."""
    return float(max_delay) + float(control_period)


# -- reports as text key/value pairs (diagnostic_msgs/KeyValue) --------------------------------------------
def report_values(stats: Mapping[str, Any]) -> list[tuple[str, str]]:
    """An edge's statistics as (key, text) pairs: numbers exactly (``repr``), None as ``none``."""
    pairs = []
    for key, value in stats.items():
        if value is None:
            text = "none"
        elif isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            text = str(value)
        else:
            text = repr(int(value)) if isinstance(value, (int, np.integer)) else repr(float(value))
        pairs.append((str(key), text))
    return pairs


def report_from_values(pairs: Iterable[tuple[str, str]]) -> dict[str, Any]:
    """The statistics :func:`report_values` wrote: whole numbers as int, other numbers as float,
    ``none`` as None, any other text as it is."""
    out: dict[str, Any] = {}
    for key, text in pairs:
        value: Any = text
        if text == "none":
            value = None
        else:
            for kind in (int, float):
                try:
                    value = kind(text)
                    break
                except ValueError:
                    continue
        out[key] = value
    return out


# -- the actuators ---------------------------------------------------------------------------------------
def disturb_command(v, omega, v_bias=0.0, omega_bias=0.0, slip=0.0, omega_slip=0.0) -> tuple[np.ndarray, np.ndarray]:
    """What a disturbed robot does with the command (v, omega): ``((1 - slip) v + v_bias,
    (1 - omega_slip) omega + omega_bias)``. ``slip`` is wheel slip, a multiplicative speed error
    (0.1: the robot covers 10 % less than commanded; negative: more), ``v_bias`` / ``omega_bias``
    an additive disturbance (m/s, rad/s). Vectorised: every argument broadcasts (robots, runs)."""
    v_out = (1.0 - np.asarray(slip, dtype=float)) * np.asarray(v, dtype=float) + v_bias
    omega_out = (1.0 - np.asarray(omega_slip, dtype=float)) * np.asarray(omega, dtype=float) + omega_bias
    return v_out, omega_out


@dataclass(frozen=True)
class ActuatorDisturbance:
    """A robot's actuator disturbance (:func:`disturb_command`), applied by a simulator to the
    command it integrates, after the actuator limits: the odometry then shows what the robot did."""

    v_bias: float = 0.0
    omega_bias: float = 0.0
    slip: float = 0.0
    omega_slip: float = 0.0

    KEYS = ("v_bias", "omega_bias", "slip", "omega_slip")

    @property
    def none(self) -> bool:
        return not any(getattr(self, k) for k in self.KEYS)

    def apply(self, v, omega) -> tuple[np.ndarray, np.ndarray]:
        return disturb_command(v, omega, self.v_bias, self.omega_bias, self.slip, self.omega_slip)

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.KEYS}

    @classmethod
    def from_fields(cls, fields: Fields) -> ActuatorDisturbance:
        """``{v_bias: m/s, omega_bias: rad/s, slip: fraction < 1, omega_slip: fraction < 1}``, each
        optional (0); a slip of 1 or more would stop or reverse the robot, and is refused."""
        fields.expect_keys(cls.KEYS)
        values = {k: fields.number(k, 0.0) for k in cls.KEYS}
        for key in ("slip", "omega_slip"):
            if values[key] >= 1.0:
                fields.fail(key, f"expected a fraction below 1 (the share of the command lost), got {values[key]!r}")
        return cls(**values)
