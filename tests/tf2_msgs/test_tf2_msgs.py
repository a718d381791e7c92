"""The tf2_msgs built from the standard definition (ros2_ws/src/tf2_msgs) is the real type on the
wire: its type hash, which covers the full type name and every field, is Jazzy's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

tf2_msgs = pytest.importorskip("tf2_msgs.msg")

#: Jazzy's tf2_msgs/msg/TFMessage (shared/notes: computed with rosidl_generator_type_description
#: over the standard definition; the same procedure reproduces the installed TransformStamped's)
REAL_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def test_the_installed_type_description_has_the_real_hash():
    from ament_index_python.packages import get_package_share_directory

    description = Path(get_package_share_directory("tf2_msgs")) / "msg" / "TFMessage.json"
    hashes = {h["type_name"]: h["hash_string"] for h in json.loads(description.read_text())["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == REAL_HASH


@pytest.mark.ros
def test_a_publisher_offers_the_real_hash(ros_context):
    import rclpy

    node = rclpy.create_node("tf_hash_probe", context=ros_context)
    try:
        node.create_publisher(tf2_msgs.TFMessage, "/tf_hash_probe", 1)
        (info,) = node.get_publishers_info_by_topic("/tf_hash_probe")  # its own: known at once
        assert str(info.topic_type_hash) == REAL_HASH
    finally:
        node.destroy_node()
