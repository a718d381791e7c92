"""A follower node: the consensus protocol of Section 5 for one robot, from its neighbours only.

Namespace ``/follower_<i>`` (by convention); relative topics ``odom`` (in), ``cmd_vel`` and
``state`` (out); and, absolute, the ``state`` topic of each neighbour it hears
(``/<neighbour>/state``, cmas_msgs/AgentState), the leader's among them when ``leader_weight`` > 0.
No other information reaches it: no global state, no shared memory.

Each control step it drives with v = v_i and omega = phi_i' of eq. (30), phi_i being its measured
(unwrapped) heading and v_i its speed state, advanced by eq. (31). A neighbour whose last state is
older than ``neighbour_timeout`` s (simulated) — or never heard — stops the robot (zero command,
``healthy`` false in its state) until fresh data arrives: it never drives on stale inputs.
Its statistics count the control steps it stopped for each stale source
(``stale_neighbour_stops``: source -> steps).

Parameters: ``leader_id``, ``leader_weight`` (m_i), ``neighbours`` (ids) with
``neighbour_weights`` (a_ij, same order), ``initial_speed`` (v_i(0)), ``neighbour_timeout``, and
those of :class:`cmas_common.agent_node.AgentNode`: every one declared, with its description, unit
and range, from :mod:`cmas_follower.follower_parameters`.

**Impaired network**: with parameters ``network.seed`` and
``network.from.<source>.{delay,loss,duplicate}`` (a scenario's ``network:`` section, see
``cmas_tools.launch.parameters``; the channels of the sources it hears are declared once
``network.seed`` is given), every state heard goes through the inbound layer
:class:`cmas_common.impairments.Inbox`: dropped, or queued to its release time (stamp + delay,
simulated), and applied at the first decision at or after it, in release order (a late old state
can overwrite a newer one). The follower then publishes its per-edge counts (offered, delivered,
dropped, duplicated, applied, delay p50/p99) on ``diagnostics`` (diagnostic_msgs/DiagnosticArray,
one status per edge) every ``network_report_period`` s of simulated time (default 1) and when it
finishes, and writes them into its statistics file under ``network``. Without ``network.*``
parameters the states are taken as they arrive and nothing more is published.

**Switching graph**: with parameters ``graph_schedule.times`` (s, the switches),
``graph_schedule.sources`` and ``graph_schedule.weights`` (one row per switch, one weight per source:
:class:`cmas_follower.topology.FollowerSchedule`) the follower subscribes to every source it hears in
some graph, once, and at each decision applies the weights of the graph in force at the decision's
simulated time (the speed state v_i carries over; each switch is logged once and listed under
``graph_switches`` in its statistics). Only the sources of the graph in force are required: one it
does not hear now may be silent. A graph that cuts it off (no source) makes it hold its speed and
heading (omega = 0), healthy. Without ``graph_schedule.*`` the graph is fixed.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Hashable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from cmas_common.agent_node import AgentNode
from cmas_common.cdr import StateHeard, state_fields, state_heard
from cmas_common.conversions import time_msg
from cmas_common.declaration import declare
from cmas_common.impairments import (
    DIAGNOSTICS_TOPIC,
    Inbox,
    channels_from_parameters,
    least_neighbour_timeout,
    report_values,
)
from cmas_common.publishers import CountingPublisher
from cmas_common.qos import DATA_QOS
from cmas_common.runner import run_node
from cmas_common.slow_paths import slow_path
from cmas_follower.consensus import STALE_PREFIX
from cmas_follower.follower_core import FollowerCore
from cmas_follower.follower_parameters import NETWORK, PARAMETERS, SCHEDULE, channel_parameters
from cmas_msgs.msg import AgentState


class FollowerNode(AgentNode):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        p = declare(self, PARAMETERS)
        self.leader_id = p["leader_id"]
        leader_weight = p["leader_weight"]
        names = [n for n in p["neighbours"] if n]
        weights = list(p["neighbour_weights"])[: len(names)]
        self.neighbour_timeout = p["neighbour_timeout"]
        self.report_period = p["network_report_period"]
        self.diagnostics_readers = p["diagnostics_readers"]
        if len(weights) != len(names):
            raise ValueError(f"neighbour_weights: expected one weight per neighbour {names}, got {weights}")
        self.core = FollowerCore.from_parameters(p | declare(self, SCHEDULE), self.limits, self.control_rate)
        self.schedule = self.core.schedule
        self.consensus = self.core.consensus
        self.graph_switches: list[dict[str, Any]] = []
        self.heard: dict[Hashable, StateHeard] = {}  # id -> (stamp, heading, speed, leader estimate)
        self.stale_stops: dict[str, int] = {}  # source -> control steps stopped for its stale state
        sources = names + ([self.leader_id] if leader_weight > 0 else [])
        if self.schedule is not None:
            sources += [s for s in self.schedule.sources if s not in sources]
        # States read from their bytes (default) or, with CMAS_SLOW_PATHS=follower-wire, as messages
        raw = not slow_path("follower-wire")
        on_state = self._on_state_bytes if raw else self._on_state
        for source in sources:
            heard = self.create_subscription(
                AgentState, f"/{source}/state", functools.partial(on_state, source), DATA_QOS, raw=raw
            )
            self.gate.expect_writers(heard)
        self.sources = sources
        self.inbox = self._inbox(sources, self._network(sources))
        self.get_logger().info(f"follower ready: hears {', '.join(sources)} ({self.consensus!r})")
        if self.schedule is not None:
            switches = "; ".join(
                f"from {self.schedule.starts[k]:g} s: {self.schedule.hears(k)}"
                for k in range(len(self.schedule.starts))
            )
            self.get_logger().info(f"graph schedule: {switches}")

    def _network(self, sources: list[str]) -> dict[str, Any]:
        """The ``network.*`` parameters given, by name below ``network.`` (empty: none): the
        channels of the sources heard are declared only once ``network.seed`` is given."""
        seed = declare(self, NETWORK)["network.seed"]
        if seed is None:
            return {}
        given: dict[str, Any] = {"seed": seed}
        for source in sources:
            channel = declare(self, channel_parameters(source))
            given |= {k.removeprefix("network."): v for k, v in channel.items() if v is not None}
        return given

    def _inbox(self, sources: list[str], network: dict) -> Inbox | None:
        """The inbound layer of ``network.*`` (None without: states are taken as they arrive)."""
        if not network:
            return None
        seed, channels = channels_from_parameters(network)
        if sorted(channels) != sorted(sources):
            raise ValueError(
                f"network.from: expected a channel for each source heard {sources}, got {sorted(channels)}"
            )
        worst = max(sources, key=lambda s: channels[s].max_delay)
        least = least_neighbour_timeout(channels[worst].max_delay, 1.0 / self.control_rate)
        if self.neighbour_timeout <= least:
            raise ValueError(
                f"neighbour_timeout: expected more than {least:g} s (the delay of {worst}, "
                f"{channels[worst].max_delay:g} s, plus one control period), got {self.neighbour_timeout:g}"
            )
        if not (math.isfinite(self.report_period) and self.report_period > 0):
            raise ValueError(f"network_report_period: expected a positive number of s, got {self.report_period}")
        self.next_report = self.report_period
        self.report_pub = CountingPublisher(self, DiagnosticArray, DIAGNOSTICS_TOPIC)
        self.publishers_counted.append(self.report_pub)
        self.gate.expect_readers(self.report_pub.publisher, self.diagnostics_readers)
        described = "; ".join(f"{s}: {channels[s].as_dict()}" for s in sources)
        self.get_logger().info(f"impaired inbound states (seed {seed}): {described}")
        return Inbox({s: channels[s] for s in sources}, seed, self.agent_id)

    def _on_state_bytes(self, source: str, data: bytes) -> None:
        self._heard(source, state_heard(data))

    def _on_state(self, source: str, msg: AgentState) -> None:
        self._heard(source, state_fields(msg))

    def _heard(self, source: str, heard: StateHeard) -> None:
        if self.inbox is None:
            self.heard[source] = heard
        else:
            self.inbox.offer(source, heard[0], heard)

    def _switch(self, t: float) -> None:
        """Apply the schedule's graph in force at ``t`` if it is not the one in force already."""
        assert self.schedule is not None
        before = self.core.graph_index
        k = self.core.switch(t)
        if k is None:
            return
        same = self.schedule.weights(k) == self.schedule.weights(before)
        start = self.schedule.starts[k]
        self.graph_switches.append({"graph": k, "at": start, "applied": t, "changed": not same})
        heard = "unchanged for this follower" if same else f"hears {self.schedule.hears(k)}"
        self.get_logger().info(
            f"graph switch at t={t:.3f} s (graph {k}, from {start:g} s): {heard}; "
            f"speed state kept ({self.consensus.speed:.4f} m/s)"
        )

    def decide(self, t, pose):
        if self.inbox is not None:
            for source, heard in self.inbox.due(t):
                self.heard[source] = heard
        if self.schedule is not None:
            self._switch(t)
        decision = self.core.decide(t, pose, self.heard)
        if decision.status.startswith(STALE_PREFIX):  # "stale neighbour <source> (<age> s old)"
            source = decision.status.removeprefix(STALE_PREFIX).split(" ", 1)[0]
            self.stale_stops[source] = self.stale_stops.get(source, 0) + 1
        return decision

    def after_publish(self, t: float) -> None:
        if self.inbox is not None and t >= self.next_report - 1e-9:
            self._report(t)
            self.next_report = (math.floor(t / self.report_period + 1e-9) + 1) * self.report_period

    def _report(self, t: float) -> None:
        """The per-edge counts so far, one DiagnosticStatus per inbound edge, stamped ``t``."""
        assert self.inbox is not None
        report = DiagnosticArray()
        report.header.stamp = time_msg(t)
        report.header.frame_id = self.world_frame
        for edge in self.inbox.stats():
            status = DiagnosticStatus()
            status.level = DiagnosticStatus.OK
            status.name = f"{self.agent_id}: state from {edge['source']}"
            status.hardware_id = self.agent_id
            status.message = (
                f"{edge['offered']} offered, {edge['delivered']} delivered, {edge['dropped']} dropped, "
                f"{edge['duplicated']} duplicated"
            )
            status.values = [KeyValue(key=k, value=v) for k, v in report_values(edge)]
            report.status.append(status)
        self.report_pub.publish(report)

    def finish(self) -> None:
        if self.inbox is not None:
            self._report(self.last_decision_time if self.last_decision_time is not None else self.last_odom_stamp)
        super().finish()

    def extra_stats(self) -> dict[str, Any]:
        stats: dict[str, Any] = {"network": self.inbox.stats()} if self.inbox is not None else {}
        stats["stale_neighbour_stops"] = self.stale_stops
        if self.schedule is not None:
            stats["graph_switches"] = self.graph_switches
        return stats


def main(argv: list[str] | None = None) -> int:
    return run_node(FollowerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
