"""What an agent of a recorded run decided on: its odometry as it read it, and the samples it
decided on (the rules of :class:`cmas_common.agent_node.AgentNode`), for the replay check.

An agent beside cmas_sim reads ``/<robot>/odom``, stamped with mission time, in the world frame,
and decides once per control period (``decision_due``). An agent beside a robot outside cmas
(``external_robot``) reads the robot's own topics, in the robot's odometry frame, stamped by its
clock: each pose goes into the world frame by ``odom_origin`` (:func:`pose_in_world`), each time
is relative to the mission's start (``mission_start``, which ``cmas run`` keeps in the run's record,
``run/run.json``), nothing is decided before it or from ``stop_after`` on, and it decides on the
first sample of each control period's slot (``decision_slot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from cmas_common.angles import HeadingUnwrapper
from cmas_common.conversions import pose_in_world, seconds_after, yaw_from_quaternion
from cmas_common.decisions import decision_due, decision_slot
from cmas_common.delay_line import DelayLine
from cmas_tools.bag.reader import BagError


@dataclass(frozen=True)
class Odom:
    """A recorded odometry as its agent took it: mission time t, world-frame pose, whether it was finite."""

    t: float
    x: float
    y: float
    yaw: float
    finite: bool


@dataclass(frozen=True)
class AgentFrame:
    """How an agent read its odometry (the agent node's rules): its robot's topics, the mission's
    start in ns of the stamps' clock (0: the stamps are mission time, as cmas_sim's), the pose of
    the odometry frame in the world frame (None: the identity), its control rate; ``external``: one
    decision per control period's slot, none from ``stop_after`` (s, 0: never) on; its
    ``odom_delay``."""

    odom_topic: str
    cmd_vel_topic: str
    control_rate: float
    start_ns: int = 0
    origin: tuple[float, float, float] | None = None
    external: bool = False
    stop_after: float = 0.0
    odom_delay: float = 0.0  # s: the agent decides on the newest pose at least this old

    def odometry(self, msg) -> Odom:
        """A recorded odometry as the agent took it: mission time, world frame."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        t = seconds_after(msg.header.stamp.sec, msg.header.stamp.nanosec, self.start_ns)
        finite = all(math.isfinite(v) for v in (t, p.x, p.y, q.x, q.y, q.z, q.w))
        x, y, yaw = p.x, p.y, yaw_from_quaternion(q) if finite else math.nan
        if finite and self.origin is not None:
            x, y, yaw = pose_in_world(self.origin, x, y, yaw)
        return Odom(t, x, y, yaw, finite)


def _topic(name: str, robot: str) -> str:
    return name if name.startswith("/") else f"/{robot}/{name}"


def agent_frame(p: dict, robot: str, run: dict | None) -> AgentFrame:
    """The :class:`AgentFrame` of ``robot``'s agent from its parameters ``p`` and the run's record
    ``run`` (:func:`cmas_tools.analysis.run_status.read_run_record`: an external run's holds the
    mission's start); a :class:`BagError` if an external run's start is not known."""
    frame = AgentFrame(
        _topic(p.get("odom_topic", "odom"), robot),
        _topic(p.get("cmd_vel_topic", "cmd_vel"), robot),
        float(p.get("control_rate", 50.0)),
        stop_after=float(p.get("stop_after", 0.0)),
        odom_delay=float(p.get("odom_delay", 0.0)),
    )
    if not p.get("external_robot"):
        return frame
    start = (run or {}).get("mission_start") if (run or {}).get("kind") == "external" else None
    if start is None:
        raise BagError(
            f"run/run.json: {robot} drove a robot outside cmas, but the run's record holds no mission_start: "
            "its odometry's stamps cannot be taken to mission time"
        )
    origin = tuple(float(v) for v in p.get("odom_origin", (0.0, 0.0, 0.0)))
    return replace(
        frame,
        start_ns=int(round(float(start) * 1e9)),  # as the agent took its mission_start parameter
        origin=None if origin == (0.0, 0.0, 0.0) else (origin[0], origin[1], origin[2]),
        external=True,
    )


def team_topics(frames: dict[str, AgentFrame]) -> dict[str, tuple[str, str]]:
    """topic -> (robot, what: odom, cmd_vel or state) of every agent of ``frames``."""
    topics: dict[str, tuple[str, str]] = {}
    for robot, frame in frames.items():
        topics |= {frame.odom_topic: (robot, "odom"), frame.cmd_vel_topic: (robot, "cmd_vel")}
        topics[f"/{robot}/state"] = (robot, "state")
    return topics


def decision_instants(odometry: list[Odom], frame: AgentFrame):
    """(sample, pose) of each odometry sample an agent decides on, in order: none before the
    mission's start or from ``stop_after`` on; a robot outside cmas on the first of each control
    period's slot, else the agents' rule ``decision_due``. ``pose`` is what the agent decided on,
    as :meth:`cmas_common.agent_node.AgentNode._odometry` makes it: (x, y, heading) with the
    heading unwrapped over every finite sample, through its ``odom_delay`` line (the newest pose
    at least that old); None for a non-finite sample (refused: a zero command)."""

    last, last_slot = None, None
    unwrap, delay = HeadingUnwrapper(), DelayLine(frame.odom_delay)
    for odom in odometry:
        if odom.t < 0:
            continue
        if frame.stop_after and odom.t >= frame.stop_after:
            return
        if not odom.finite:
            yield odom, None
            continue
        pose = delay.push(odom.t, (odom.x, odom.y, unwrap(odom.yaw)))
        if frame.external:  # as AgentNode._odometry: one decision per slot k/rate to (k+1)/rate
            slot = decision_slot(odom.t, frame.control_rate)
            if last_slot is not None and slot <= last_slot:
                continue
            last_slot = slot
        elif not decision_due(odom.t, last, frame.control_rate):
            continue
        last = odom.t
        yield odom, pose
