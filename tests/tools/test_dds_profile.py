"""The Fast DDS profile of a run's nodes: written whole, accepted by Fast DDS, a user's own left alone."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from cmas_tools.launch.dds_profile import HEARTBEAT_PERIOD_S, PROFILE_VARIABLES, profile_environment, profile_xml

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}

NODE = (
    "import rclpy; from std_msgs.msg import String; rclpy.init(); node = rclpy.create_node('profiled'); "
    "node.create_publisher(String, 'probe', 10); print('up', flush=True); rclpy.shutdown()"
)


def test_the_profile_sets_the_default_writers_heartbeat_period(tmp_path):
    env = profile_environment(tmp_path, {})
    assert env == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "fastdds.xml")}
    writer = ET.parse(tmp_path / "fastdds.xml").getroot().find("p:data_writer", NS)
    assert writer is not None and writer.get("is_default_profile") == "true"
    period = writer.find("p:times/p:heartbeatPeriod", NS)
    assert period is not None
    seconds = int(period.findtext("p:sec", namespaces=NS)) + 1e-9 * int(period.findtext("p:nanosec", namespaces=NS))
    assert seconds == pytest.approx(HEARTBEAT_PERIOD_S) and seconds < 3.0, "shorter than Fast DDS's default"
    assert ET.fromstring(profile_xml(1.5)).find("p:data_writer/p:times/p:heartbeatPeriod/p:nanosec", NS).text == (
        "500000000"
    )


@pytest.mark.parametrize("variable", PROFILE_VARIABLES)
def test_a_users_own_profile_is_left_alone(tmp_path, variable):
    assert profile_environment(tmp_path, {variable: "/etc/mine.xml"}) == {}
    assert not (tmp_path / "fastdds.xml").exists()


def run_node_with(profile: str, domain_id: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": profile, "ROS_DOMAIN_ID": str(domain_id)}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return subprocess.run([sys.executable, "-c", NODE], capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.ros
@pytest.mark.processes
def test_fast_dds_accepts_the_profile_and_reports_a_broken_one(tmp_path, domain_id):
    profile_environment(tmp_path, {})
    good = run_node_with(str(tmp_path / "fastdds.xml"), domain_id)  # Fast DDS logs on stdout
    assert good.stdout.strip() == "up" and "XMLPARSER" not in good.stdout + good.stderr, good.stdout + good.stderr
    broken = tmp_path / "broken.xml"  # the same profile with a misspelt tag: what Fast DDS says of it
    broken.write_text(profile_xml().replace("<sec>", "<sex>").replace("</sec>", "</sex>"))
    bad = run_node_with(str(broken), domain_id)
    assert "XMLPARSER" in bad.stdout and "Error parsing" in bad.stdout, bad.stdout + bad.stderr
