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
those of :class:`cmas_leader.agent_node.AgentNode`.
"""

from __future__ import annotations

import sys

from cmas_leader.agent_node import AgentNode
from cmas_leader.ros_shell import DATA_QOS, run_node, stamp_seconds
from cmas_msgs.msg import AgentState

from .consensus import FollowerConsensus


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
        self.heard: dict[str, tuple[float, float, float]] = {}  # id -> (stamp, heading, speed)
        sources = names + ([self.leader_id] if leader_weight > 0 else [])
        for source in sources:
            self.create_subscription(AgentState, f"/{source}/state", lambda m, s=source: self._on_state(s, m), DATA_QOS)
        self.sources = sources
        self.get_logger().info(f"follower ready: hears {', '.join(sources)} ({self.consensus!r})")

    def _on_state(self, source: str, msg: AgentState) -> None:
        self.heard[source] = (stamp_seconds(msg.header.stamp), msg.consensus_heading, msg.consensus_speed)

    def decide(self, t, pose):
        for source in self.sources:
            if source not in self.heard:
                return 0.0, 0.0, pose[2], 0.0, f"waiting for {source}"
            age = t - self.heard[source][0]
            if age > self.neighbour_timeout:
                return 0.0, 0.0, pose[2], 0.0, f"stale neighbour {source} ({age:.2f} s old)"
        neighbours = {j: self.heard[j][1:] for j in self.consensus.neighbour_weights}
        leader = self.heard[self.leader_id][1:] if self.consensus.hears_leader else None
        try:
            cmd = self.consensus.step(pose[2], neighbours, leader, 1.0 / self.control_rate)
        except ValueError as exc:  # a neighbour sent a non-finite state
            return 0.0, 0.0, pose[2], 0.0, f"bad neighbour data: {exc}"
        return cmd.v, cmd.omega, pose[2], cmd.v, "ok"


def main(argv: list[str] | None = None) -> int:
    return run_node(FollowerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
