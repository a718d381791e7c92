"""The team's frames (cmas_sim.frames): /tf written as bytes is the TFMessage built field by field,
the wheels turn as they roll, the URDF (cmas_sim.burger) names the frames /tf carries, at the
Burger's dimensions, and an external robot's odometry frame is placed where its agent takes it."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from cmas_common.conversions import pose_in_world
from cmas_sim.backends import KinematicTeam
from cmas_sim.burger import Burger, burger_urdf
from cmas_sim.frames import TeamFrames, TransformsWire, odometry_origins, transforms_message

tf2_msgs = pytest.importorskip("tf2_msgs.msg")


@pytest.mark.parametrize("robots", [["leader"], ["leader", "follower_1", "f2", "a_much_longer_robot_name_12"]])
def test_the_bytes_hold_the_message_built_field_by_field(robots):
    frames = TeamFrames(robots, "world")
    wire = TransformsWire(frames.dynamic_pairs)
    for t, k in ((0.0, 0.0), (12.34, 1.0), (1e5 + 0.02, -3.0)):
        poses = [(0.5 * i + k, -1.25 * i, k * math.pi / 3 + i) for i in range(len(robots))]
        wheels = [(k * 10 + i, -k * 7 - i) for i in range(len(robots))]
        transforms = frames.dynamic(poses, wheels)
        built = transforms_message(t, frames.dynamic_pairs, transforms)
        written = deserialize_message(wire.encode(t, transforms), tf2_msgs.TFMessage)
        assert written == built
        assert [(x.header.frame_id, x.child_frame_id) for x in written.transforms] == frames.dynamic_pairs
        n = len(robots)
        yaw = [2 * math.atan2(x.transform.rotation.z, x.transform.rotation.w) for x in written.transforms[:n]]
        assert [math.remainder(a - p[2], 2 * math.pi) for a, p in zip(yaw, poses)] == pytest.approx([0.0] * n)
        turned = [2 * math.atan2(x.transform.rotation.y, x.transform.rotation.w) for x in written.transforms[n:]]
        flat = [a for pair in wheels for a in pair]
        assert [math.remainder(a - b, 2 * math.pi) for a, b in zip(turned, flat)] == pytest.approx([0.0] * 2 * n)


def test_the_kinematic_wheels_roll_without_slipping():
    team, body = KinematicTeam(np.zeros((2, 3)), 0.005), Burger()
    for _ in range(400):  # 2 s
        team.step(np.array([0.2, 0.0]), np.array([0.5, -1.0]))
    half = body.wheel_separation / 2
    expected = [
        [(0.2 - 0.5 * half) / 0.033 * 2, (0.2 + 0.5 * half) / 0.033 * 2],
        [1.0 * half / 0.033 * 2, -half / 0.033 * 2],
    ]
    np.testing.assert_allclose(team.wheel_angles(), expected, rtol=1e-12)


def test_the_urdf_names_the_frames_of_tf_at_the_burgers_dimensions():
    body = Burger()
    root = ET.fromstring(burger_urdf("leader", body))
    links = {link.get("name"): link for link in root.iter("link")}
    assert set(links) == {
        f"leader/{name}"
        for name in ("base_footprint", "base_link", "wheel_left_link", "wheel_right_link", "caster_back_link")
    }
    joints = {j.get("name"): j for j in root.iter("joint")}
    origin = {name: [float(v) for v in j.find("origin").get("xyz").split()] for name, j in joints.items()}
    assert origin["leader/base_joint"] == [0, 0, 0.010]
    assert origin["leader/wheel_left_joint"] == pytest.approx([0, 0.080, 0.023])  # the axle at 0.033 m: r
    assert origin["leader/wheel_right_joint"] == pytest.approx([0, -0.080, 0.023])
    assert origin["leader/caster_back_joint"] == pytest.approx([-0.081, 0, -0.004])
    assert {j.get("type") for name, j in joints.items() if "wheel" in name} == {"continuous"}
    assert sum(float(m.get("value")) for m in root.iter("mass")) == pytest.approx(0.8257 + 2 * 0.0285 + 0.005)
    frames = TeamFrames(["leader"], "world", body)
    named = {frame for pair in frames.dynamic_pairs + frames.static_pairs for frame in pair}
    assert set(links) <= named, "every URDF link has its transform on /tf or /tf_static"
    static = dict(zip(frames.static_pairs, frames.static()))
    assert static[("leader/base_footprint", "leader/base_link")][:3] == (0.0, 0.0, 0.010)
    assert static[("leader/base_link", "leader/caster_back_link")][:3] == pytest.approx((-0.081, 0, -0.004))


def test_an_odometry_frames_origin_moves_a_pose_as_the_agent_takes_it_into_the_world():
    """/tf_static's world -> <robot>/odom of a robot outside cmas (odometry_origins) applied to an
    odometry pose gives the pose the agent computes (cmas_common.conversions.pose_in_world)."""
    origin = (2.1, 0.05, math.pi / 2)
    (placed,) = odometry_origins(12.5, "world", ["leader/odom"], [origin]).transforms
    assert (placed.header.frame_id, placed.child_frame_id) == ("world", "leader/odom")
    assert placed.header.stamp.sec == 12 and placed.header.stamp.nanosec == 500_000_000
    tr, q = placed.transform.translation, placed.transform.rotation
    turn = 2 * math.atan2(q.z, q.w)
    for x, y, yaw in ((0.0, 0.0, 0.0), (0.3, -0.2, 1.0)):
        moved = (tr.x + math.cos(turn) * x - math.sin(turn) * y, tr.y + math.sin(turn) * x + math.cos(turn) * y)
        world = pose_in_world(origin, x, y, yaw)
        assert moved == pytest.approx(world[:2], abs=1e-12) and turn + yaw == pytest.approx(world[2], abs=1e-12)
