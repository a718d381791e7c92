"""The leader node: tracks the reference with the convex law (or Kanayama) on its own odometry.

Namespace ``/leader`` (by convention); relative topics:
``odom`` (in, nav_msgs/Odometry), ``cmd_vel`` (out, geometry_msgs/Twist), ``state`` (out,
cmas_msgs/AgentState: what the followers hear), ``tracking_error`` (out, cmas_msgs/TrackingError).

Parameters: ``controller`` (convex | kanayama), ``gains_file`` (a gain file, loaded and verified
at start; a file that fails is refused), ``allow_uncertified`` (accept a file marked uncertified,
such as the paper's Appendix gains, with a warning), ``allow_clipping`` (accept a gain file whose
scheduling box misses the reference's omega_r or v_r, with a warning; refused otherwise),
``duration`` (s, the mission's length that check covers; 0: one period of the reference, or an
open path's length), ``kanayama.kx|ky|ktheta``, ``reference.*`` (the trajectory, as in the
scenario file), and those of :class:`AgentNode`: declared, with their descriptions, units and
ranges, from :mod:`cmas_leader.leader_parameters`.
"""

from __future__ import annotations

import sys

from cmas_common.agent_node import AgentNode
from cmas_common.conversions import time_msg
from cmas_common.decisions import AgentDecision
from cmas_common.declaration import declare
from cmas_common.publishers import CountingPublisher
from cmas_common.runner import run_node
from cmas_leader.controllers import make_controller
from cmas_leader.leader_parameters import PARAMETERS, REFERENCE
from cmas_leader.trajectories import reference_from_parameters
from cmas_msgs.msg import TrackingError


class LeaderNode(AgentNode):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        p = declare(self, PARAMETERS)
        given = {k: v for k, v in declare(self, REFERENCE).items() if v is not None}
        reference = {name.removeprefix("reference."): value for name, value in given.items()}
        kanayama = {k.removeprefix("kanayama."): v for k, v in p.items() if k.startswith("kanayama.")}
        if not reference:
            raise ValueError("reference: no reference.* parameters given (e.g. reference.type: circle)")
        self.trajectory = reference_from_parameters(reference)
        self.controller, notes = make_controller(
            p["controller"],
            p["gains_file"] or None,
            p["allow_uncertified"],
            kanayama,
            reference=self.trajectory,
            duration=p["duration"] or None,
            allow_clipping=p["allow_clipping"],
        )
        for note in notes:
            self.get_logger().warn(note)
        self.error_pub = CountingPublisher(self, TrackingError, "tracking_error")
        self.publishers_counted.append(self.error_pub)
        self.gate.expect_readers(self.error_pub.publisher, p["tracking_error_readers"])
        self.last_output = None
        self.last_ref = None
        self.get_logger().info(f"leader ready: {self.controller.name} controller, reference {self.trajectory!r}")

    def decide(self, t, pose):
        ref = self.trajectory.sample(t)
        out = self.controller.command(pose, ref)
        self.last_output, self.last_ref = out, ref
        return AgentDecision(out.v, out.omega, consensus_heading=pose[2], consensus_speed=out.v)

    def after_publish(self, t: float) -> None:
        out, ref = self.last_output, self.last_ref
        if out is None or ref is None:
            return
        self.last_output = None
        msg = TrackingError()
        msg.header.stamp = time_msg(t)
        msg.header.frame_id = self.world_frame
        msg.controller = self.controller.name
        msg.e_x, msg.e_y, msg.e_s, msg.e_c = (float(e) for e in out.error)
        msg.x_ref, msg.y_ref, msg.heading_ref, msg.v_ref, msg.omega_ref = ref.x, ref.y, ref.phi, ref.v, ref.omega
        msg.zeta = [float(z) for z in out.zeta]
        msg.zeta_clipped = bool(out.zeta_clipped)
        msg.v_b, msg.omega_b = float(out.u_b[0]), float(out.u_b[1])
        v_cmd, omega_cmd = self.limits.saturate(out.v, out.omega)
        msg.v_cmd, msg.omega_cmd = float(v_cmd), float(omega_cmd)
        self.error_pub.publish(msg)


def main(argv: list[str] | None = None) -> int:
    return run_node(LeaderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
