"""The live view (cmas_tools.live.foxglove_bridge): ``cmas run --foxglove`` and ``cmas replay
--foxglove`` serve the run's topics over the Foxglove WebSocket protocol (foxglove-sdk). A client
written here from the protocol (websockets, the server's subprotocol) receives the channel
advertisements, subscribes, and decodes the CDR payloads with rclpy; the server is not reachable
on a non-loopback address by default; a port in use is one line."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import CMAS, REPO_ROOT, SCENARIOS, next_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.processes]

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")

#: The subprotocols a client offers: foxglove-sdk 0.30 speaks ``foxglove.sdk.v1`` and refuses a
#: client that offers only the older ``foxglove.websocket.v1`` (HTTP 400, measured); Foxglove and
#: Lichtblick offer what their version speaks.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
ROBOTS = ["leader", "follower_1", "follower_2", "follower_3", "follower_4", "follower_5"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def live_view(port: int, wanted: set[str], subscribe: str, messages: int, timeout: float = 90.0):
    """Connect (retrying until the server is up), collect advertisements until every topic of
    ``wanted`` is advertised, subscribe to ``subscribe`` and return (advertised channels by topic,
    [(log time, payload)] of ``messages`` messages, the negotiated subprotocol)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.3)
    channels: dict[str, dict] = {}
    received: list[tuple[int, bytes]] = []
    async with ws:
        subscribed = False
        while len(received) < messages:
            frame = await asyncio.wait_for(ws.recv(), timeout=max(1.0, deadline - time.monotonic()))
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    channels.update({c["topic"]: c for c in message["channels"]})
                if not subscribed and wanted <= set(channels):
                    request = {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels[subscribe]["id"]}]}
                    await ws.send(json.dumps(request))
                    subscribed = True
            elif frame[0] == 0x01:  # messageData: opcode, subscription id (u32), log time (u64), payload
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                assert subscription == 1
                received.append((log_time, frame[13:]))
        return channels, received, ws.subprotocol


def check_odometry(channels: dict, received: list, topic: str) -> None:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    channel = channels[topic]
    assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
        "cdr",
        "nav_msgs/msg/Odometry",
        "ros2msg",
    )
    assert "MSG: geometry_msgs/PoseWithCovariance" in channel["schema"]  # the full definition, as the bag has it
    stamps = []
    for _, payload in received:
        odom = deserialize_message(payload, Odometry)
        stamps.append(odom.header.stamp.sec + 1e-9 * odom.header.stamp.nanosec)
    assert all(b > a for a, b in zip(stamps, stamps[1:])), f"the stamps advance: {stamps}"


def layout_topics() -> set[str]:
    """The topics docs/foxglove-layout.json's panels name (message paths cut at the topic)."""
    text = (REPO_ROOT / "docs" / "foxglove-layout.json").read_text()
    topics = {
        re.match(r"/[^./]+/[^./\[{]+", path).group(0) for path in re.findall(r'"(/[a-z_0-9]+/[a-z_]+[^"]*)"', text)
    }
    assert {"/leader/path", "/cmas/markers", "/leader/tracking_error"} <= topics
    return topics


def non_loopback_address() -> str | None:
    """This machine's address on its outward interface (a UDP socket's connect sends nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: only picks the route
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


def wait_for_line(log: Path, text: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if text in log.read_text():
            return
        time.sleep(0.2)
    pytest.fail(f"{text!r} never came: {log.read_text()}")


def test_a_viewer_that_connects_late_still_gets_the_latched_topics(executor, ros_context):
    """A transient-local topic (a robot's description, /tf_static) is sent once at the start: the
    bridge keeps it and logs it again to a client that subscribes after it came."""
    import threading

    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from cmas_tools.launch.parameters import as_parameter_overrides
    from cmas_tools.live.foxglove_bridge import FoxgloveBridge

    port = free_port()
    publisher = Node("describer", context=ros_context)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    description = publisher.create_publisher(String, "/leader/robot_description", latched)
    description.publish(String(data="<robot name='leader'/>"))
    bridge = FoxgloveBridge(context=ros_context, parameter_overrides=as_parameter_overrides({"port": port}))
    for node in (publisher, bridge):
        executor.add_node(node)
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        deadline = time.monotonic() + 30
        while not (bridge.latched and all(kept for _, kept in bridge.latched.values())) and time.monotonic() < deadline:
            time.sleep(0.05)  # the description reached the bridge before any client
        assert bridge.latched, "the bridge never kept the transient-local description"
        topic = "/leader/robot_description"
        channels, received, _ = asyncio.run(live_view(port, {topic}, topic, messages=1, timeout=30))
    finally:
        done.set()
        spinner.join()
    assert channels[topic]["schemaName"] == "std_msgs/msg/String"
    assert deserialize_message(received[0][1], String).data == "<robot name='leader'/>"


def test_cmas_run_serves_every_robot_live_and_only_on_loopback(tmp_path, domain_id):
    port = free_port()
    out, log = tmp_path / "run", tmp_path / "run.log"
    command = [str(CMAS), "run", "--scenario", str(SCENARIOS / "paper.yaml"), "--duration", "30", "--speed", "1"]
    command += ["--foxglove", "--foxglove-port", str(port), "--domain-id", str(domain_id), "--out", str(out)]
    command += ["--layout", "one-process"]  # the same nodes and topics as processes (test_layouts), less CPU
    with open(log, "w") as handle:
        proc = subprocess.Popen(command, stdout=handle, stderr=subprocess.STDOUT)
    try:
        wait_for_line(log, "run: started", proc)
        wanted = {f"/{r}/{t}" for r in ROBOTS for t in ("odom", "cmd_vel")}
        wanted |= {"/leader/tracking_error", "/leader/path", "/cmas/markers"}
        wanted |= layout_topics()  # every topic docs/foxglove-layout.json shows
        channels, received, subprotocol = asyncio.run(live_view(port, wanted, "/leader/odom", messages=5))
        assert subprotocol in SUBPROTOCOLS
        assert wanted <= set(channels), sorted(wanted - set(channels))
        check_odometry(channels, received, "/leader/odom")
        address = non_loopback_address()
        if address is not None:
            with pytest.raises(OSError), socket.create_connection((address, port), timeout=2.0):
                pass  # refused: the server listens on 127.0.0.1 only
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=120) == 130, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
    text = (out / "logs" / "foxglove.log").read_text()
    assert f"ws://127.0.0.1:{port}" in text and "messages forwarded" in text
    if address is None:
        pytest.skip("no non-loopback address on this machine: the loopback-only check could not run")


def test_cmas_replay_serves_a_bag_live(tmp_path, paper_lockstep_run):
    run, _ = paper_lockstep_run
    port = free_port()
    log = tmp_path / "replay.log"
    command = [str(CMAS), "replay", str(run / "bag"), "--rate", "0.5", "--wait-for-subscribers", "20"]
    command += ["--foxglove", "--foxglove-port", str(port), "--domain-id", str(next_domain_id())]
    with open(log, "w") as handle:
        proc = subprocess.Popen(command, stdout=handle, stderr=subprocess.STDOUT)
    try:
        wanted = {f"/{r}/odom" for r in ROBOTS}
        channels, received, _ = asyncio.run(live_view(port, wanted, "/follower_3/odom", messages=5))
        check_odometry(channels, received, "/follower_3/odom")
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)


def test_a_port_in_use_is_one_line(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run(
            [str(CMAS), "run", "--foxglove", "--foxglove-port", str(port), "--out", str(tmp_path / "x")],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"port {port} on 127.0.0.1 is in use" in lines[0], result.stderr
    assert not (tmp_path / "x").exists()


def test_foxglove_sdk_missing_is_one_line(tmp_path):
    """``cmas run --foxglove`` where foxglove-sdk cannot be imported: one line, nothing made."""
    script = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "foxglove":
            raise ImportError("no foxglove here")
sys.meta_path.insert(0, Block())
from cmas_tools.cli import main
sys.exit(main(["run", "--foxglove", "--out", {str(tmp_path / "x")!r}]))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "foxglove-sdk package, which is not installed" in lines[0], result.stderr
    assert not (tmp_path / "x").exists()
