"""``cmas run``: refuses bad scenarios before spawning anything; records a whole run faithfully."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from support import REPO_ROOT, SCENARIOS

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"


def write_scenario(tmp_path: Path, edit) -> Path:
    data = copy.deepcopy(yaml.safe_load(PAPER.read_text()))
    edit(data)
    path = tmp_path / "scenario.yaml"  # its package:// gain paths are valid from anywhere
    path.write_text(yaml.safe_dump(data))
    return path


def cmas(*args, env=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CMAS), *map(str, args)], capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})}
    )


def _graph_unknown(d):
    d["followers"][2]["neighbours"] = {"follower_9": 1.0}


def _graph_unreachable(d):
    d["followers"][4]["neighbours"] = {}
    d["followers"][4]["leader_weight"] = 0.0


def _missing_gains(d):
    d["leader"]["gains"] = "/nonexistent/gains.json"
    del d["leader"]["synthesis"]  # nothing to synthesize it from either


BAD = {
    "unknown robot in the graph": (_graph_unknown, [], "follower_9"),
    "follower without a path from the leader": (_graph_unreachable, [], "follower_5"),
    "missing gain file": (_missing_gains, [], "/nonexistent/gains.json"),
    "non-positive duration": (lambda d: None, ["--duration", "0"], "--duration"),
    "non-positive duration in the file": (lambda d: d.update(duration=-1), [], "duration"),
    "typo in a key": (lambda d: d["leader"].update(controler="convex"), [], "controler"),
    "clock rate not a whole fraction of the control rate": (
        lambda d: d["rates"].update(clock=7.0),
        [],
        "rates.clock: expected rates.control (50 Hz) divided by a whole number",
    ),
    "a robot named like one of the run's processes": (
        lambda d: d["followers"][0].update(id="recorder"),
        [],
        "'recorder' is taken by the run itself",
    ),
    "clock rate above the control rate": (
        lambda d: d["rates"].update(clock=100.0),
        [],
        "rates.clock: expected rates.control (50 Hz) divided by a whole number",
    ),
}


@pytest.mark.parametrize("case", list(BAD), ids=lambda c: c.replace(" ", "-"))
def test_bad_scenario_stops_before_spawning(tmp_path, case):
    edit, extra, named = BAD[case]
    scenario = write_scenario(tmp_path, edit)
    out = tmp_path / "run"
    result = cmas("run", "--scenario", scenario, "--out", out, *extra)
    assert result.returncode == 1, result.stdout + result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("cmas run: error:")]
    assert len(errors) == 1 and named in errors[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not (out / "logs").exists(), "nothing may be spawned"


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    result = cmas("run", "--scenario", PAPER, "--out", blocker / "run")
    assert result.returncode == 1
    assert "cmas run: error: --out: cannot write to" in result.stderr, result.stderr


def test_existing_output_folder_is_refused(tmp_path):
    (tmp_path / "old.txt").write_text("keep me")
    result = cmas("run", "--scenario", PAPER, "--out", tmp_path)
    assert result.returncode == 1 and "exists and is not an empty folder" in result.stderr
    assert (tmp_path / "old.txt").read_text() == "keep me"


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize("layout", [(), ("--one-process",)], ids=["a process per node", "one process"])
def test_run_records_every_message(tmp_path, domain_id, layout):
    """A few simulated seconds as separate processes (or, with --one-process, as nodes of one
    process); the bag holds every message every node sent, and the leader tracks as offline."""
    out = tmp_path / "run"
    result = cmas(
        "run",
        "--scenario",
        PAPER,
        "--duration",
        3.04,
        "--speed",
        0,
        "--out",
        out,
        "--domain-id",
        domain_id,
        "--progress",
        "off",
        *layout,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    bag = out / "bag"
    metrics = json.loads((bag / "metrics.json").read_text())
    for key in ("rms_x", "rms_y"):
        assert metrics["leader"][key] > 0
    assert set(metrics["followers"]) == {f"follower_{i}" for i in range(1, 6)}
    for f in metrics["followers"].values():
        assert {"final_speed_error", "final_heading_error"} <= set(f)

    robots = ["leader"] + [f"follower_{i}" for i in range(1, 6)]
    expected_types = {"/clock": "rosgraph_msgs/msg/Clock", "/leader/tracking_error": "cmas_msgs/msg/TrackingError"}
    expected_types |= {"/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage"}  # REP 105 frames
    for r in robots:
        expected_types |= {
            f"/{r}/odom": "nav_msgs/msg/Odometry",
            f"/{r}/cmd_vel": "geometry_msgs/msg/Twist",
            f"/{r}/state": "cmas_msgs/msg/AgentState",
            f"/{r}/robot_description": "std_msgs/msg/String",
        }
    sent = {}
    for stats in (out / "stats").glob("*.json"):
        sent.update(json.loads(stats.read_text()).get("published", {}))
    assert set(sent) == set(expected_types), f"publishers' counts: {sorted(sent)}"
    odometry = sent["/leader/odom"]  # /clock goes out with every 5th odometry (10 Hz of 50) and with the last;
    # 3.04 s is no whole number of clock periods: the last odometry (t = 3.04 s) is not a 5th one
    assert sent["/clock"] == len(set(range(0, odometry, 5)) | {odometry - 1}), sent
    expected_types["/cmas/stop"] = "std_msgs/msg/Empty"  # the team-wide stop's topic: recorded, nothing sent on it

    # independent reader 1: rosbags
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = REPO_ROOT / "ros2_ws" / "src" / "cmas_msgs" / "msg"
    for name in ("AgentState", "TrackingError"):
        typestore.register(get_types_from_msg((msg_dir / f"{name}.msg").read_text(), f"cmas_msgs/msg/{name}"))
    counts = {}
    with AnyReader([bag], default_typestore=typestore) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == expected_types
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts == sent, "recorded counts must equal the counts the publishers sent"

    # independent reader 2: mcap + mcap_ros2 decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = bag.glob("*.mcap")
    mcap_counts = {}
    with open(mcap_file, "rb") as f:
        for schema, channel, _, _decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            assert schema.name == expected_types[channel.topic]
            assert "offered_qos_profiles" in channel.metadata and channel.metadata.get(
                "topic_type_hash", ""
            ).startswith("RIHS01_")
            mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
    assert mcap_counts == sent
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["status"] == "complete" and metrics["health"]["reasons"] == [], metrics["health"]
    by_process = metrics["runtime"]["mission_cpu_percent_by_process"]
    assert set(by_process) == ({"team", "viz"} if layout else {"recorder", "simulator", "viz", *robots}), by_process
    # the distributed system adds no error of its own: metrics.json against the offline simulator
    from cmas_tools.commands.offline import offline_leader_run, offline_summary
    from cmas_tools.scenario import load_scenario

    offline = offline_summary(offline_leader_run(load_scenario(PAPER), duration=3.04))
    for key in ("rms_x", "rms_y"):
        assert metrics["leader"][key] == pytest.approx(offline[key], rel=0.05), (
            key,
            metrics["leader"][key],
            offline[key],
        )


def start_long_run(tmp_path: Path, domain_id: int, *extra: str):
    """Start a 60 s real-time run; return (process, run folder, stdout file) once its clock started."""
    import time

    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    with open(log, "w") as stdout_file:
        proc = subprocess.Popen(
            [
                str(CMAS),
                "run",
                "--scenario",
                str(PAPER),
                "--duration",
                "60",
                "--speed",
                "1",
                "--out",
                str(out),
                "--domain-id",
                str(domain_id),
                "--progress",
                "off",
                *extra,
            ],
            stdout=stdout_file,
            stderr=subprocess.PIPE,
            text=True,
        )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and "run: started" not in log.read_text() and proc.poll() is None:
        time.sleep(0.2)
    assert "run: started" in log.read_text(), f"the run never started: {log.read_text()}"
    time.sleep(3.0)  # let the mission run a little
    return proc, out, log


@pytest.mark.ros
@pytest.mark.processes
def test_a_dead_node_stops_the_run_and_is_named(tmp_path, domain_id):
    """Kill follower_3 mid-run: cmas run stops the others, names it, and the bag is still readable."""
    import signal

    proc, out, log = start_long_run(tmp_path, domain_id)
    try:
        found = subprocess.run(
            ["pgrep", "-f", f"__ns:=/follower_3 --params-file {out}"], capture_output=True, text=True
        )
        assert found.stdout.strip(), "follower_3 is not running"
        os.kill(int(found.stdout.split()[0]), signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2, log.read_text() + stderr  # the run failed (cmas_tools.usage: 2)
    assert "follower_3 died (killed by signal SIGKILL)" in stderr, stderr
    assert stderr.count("follower_3 died") == 1, "said once, not again when the others stop"
    from cmas_tools.bag.reader import open_bag, topic_counts

    counts = topic_counts(open_bag(out / "bag"))
    assert counts["/leader/odom"] > 0, "the bag was finalized and holds the run up to the failure"
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["health"]["outcome"] == "failed"
    assert "follower_3" in metrics["health"]["missing_stats"], "the killed node wrote no statistics"


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize("layout", [(), ("--one-process",)], ids=["a process per node", "one process"])
def test_ctrl_c_mid_run_leaves_a_finalized_bag(tmp_path, domain_id, layout):
    """Ctrl-C mid-run: exit 130, a finalized bag holding every message sent."""
    import signal

    proc, out, log = start_long_run(tmp_path, domain_id, *layout)
    try:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, log.read_text() + stderr
    assert "interrupted" in stderr
    from cmas_tools.bag.reader import open_bag, topic_counts

    bag = open_bag(out / "bag")  # refuses a truncated file: this one must be finalized
    assert topic_counts(bag)["/clock"] > 10
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["status"] == "interrupted" and metrics["health"]["mission_completed"] is False


def test_cpu_meter_keeps_what_an_exited_child_used():
    """The mission CPU figure counts the simulator, which exits first: its last reading stands."""
    import time
    from types import SimpleNamespace

    from cmas_tools.launch.processes import CpuMeter

    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.6: pass\ntime.sleep(0.5)\n"
    child = subprocess.Popen([sys.executable, "-c", burn])
    meter = CpuMeter([SimpleNamespace(name="burner", process=child)])
    while child.poll() is None:
        meter.read()
        time.sleep(0.05)
    assert meter.read() >= 0.5, "the child's CPU before it exited is kept"
    assert meter.by_child()["burner"] == meter.read()
