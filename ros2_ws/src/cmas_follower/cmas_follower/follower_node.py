"""A follower node: the consensus protocol of Section 5 for one robot, from its neighbours only.

Namespace ``/follower_<i>`` (by convention); relative topics ``odom`` (in), ``cmd_vel`` and
``state`` (out); and, absolute, the ``state`` topic of each neighbour it hears
(``/<neighbour>/state``, cmas_msgs/AgentState), the leader's among them when ``leader_weight`` > 0.
No other information reaches it: no global state, no shared memory.

Each control step it drives with v = v_i and omega = phi_i' of eq. (30), phi_i being its measured
(unwrapped) heading and v_i its speed state, advanced by eq. (31). A neighbour whose last state is
older than ``neighbour_timeout`` s (simulated) — or never heard — stops the robot (zero command,
``healthy`` false in its state) until fresh data arrives: it never drives on stale inputs.

Parameters: ``leader_id``, ``leader_weight`` (m_i), ``neighbours`` (ids) with
``neighbour_weights`` (a_ij, same order), ``initial_speed`` (v_i(0)), ``neighbour_timeout``, and
those of :class:`cmas_common.agent_node.AgentNode`.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Hashable

from cmas_common.agent_node import AgentNode
from cmas_common.conversions import stamp_seconds
from cmas_common.decisions import AgentDecision
from cmas_common.qos import DATA_QOS
from cmas_common.runner import run_node
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_msgs.msg import AgentState


class FollowerNode(AgentNode):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        p = self.param
        self.leader_id = p("leader_id", "leader")
        leader_weight = float(p("leader_weight", 0.0))
        names = [n for n in p("neighbours", [""]) if n]
        weights = list(p("neighbour_weights", [0.0]))[: len(names)]
        self.neighbour_timeout = float(p("neighbour_timeout", 0.5))
        if len(weights) != len(names):
            raise ValueError(f"neighbour_weights: expected one weight per neighbour {names}, got {weights}")
        self.consensus = FollowerConsensus(dict(zip(names, weights)), leader_weight, float(p("initial_speed", 0.0)))
        self.heard: dict[Hashable, tuple[float, float, float]] = {}  # id -> (stamp, heading, speed)
        sources = names + ([self.leader_id] if leader_weight > 0 else [])
        for source in sources:
            heard = self.create_subscription(
                AgentState, f"/{source}/state", functools.partial(self._on_state, source), DATA_QOS
            )
            self.gate.expect_writers(heard)
        self.sources = sources
        self.get_logger().info(f"follower ready: hears {', '.join(sources)} ({self.consensus!r})")

    def _on_state(self, source: str, msg: AgentState) -> None:
        self.heard[source] = (stamp_seconds(msg.header.stamp), msg.consensus_heading, msg.consensus_speed)

    def decide(self, t, pose):
        v, omega, status = follower_decision(
            self.consensus, self.heard, self.leader_id, t, pose[2], self.neighbour_timeout, 1.0 / self.control_rate
        )
        return AgentDecision(v, omega, consensus_heading=pose[2], consensus_speed=v, status=status)


def main(argv: list[str] | None = None) -> int:
    return run_node(FollowerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
