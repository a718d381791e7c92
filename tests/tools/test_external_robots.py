"""``cmas run --external-robots``: the team driven beside a separate process standing in for an
external simulator or real robots (tests/tools/standin_robots.py: its own /<robot>/odom
publishers, wall-clock stamps, each robot's odometry starting at its own origin), and every robot
left with a zero command however the run ends; the scenario's ``external:`` section; a gain file
verified without any solver installed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from support import CMAS, REPO_ROOT, SCENARIOS

from cmas_tools.scenario import ScenarioError, load_scenario, scenario_from_dict

STANDIN = Path(__file__).with_name("standin_robots.py")
SCENARIO = SCENARIOS / "external-robots.yaml"
ROBOTS = ["leader", "follower_1", "follower_2"]


# -- the scenario's external: section (no ROS) ------------------------------------------------
def test_external_section_defaults_and_names():
    scenario = load_scenario(SCENARIO)
    leader = scenario.external_robot("leader")
    assert (leader.odom_topic, leader.cmd_vel_topic) == ("/leader/odom", "/leader/cmd_vel")
    assert leader.odom_origin == scenario.leader.pose  # odometry starting at zero where the robot stands
    paper = load_scenario("paper")  # no section: the defaults
    assert paper.external_robot("follower_2").odom_origin == paper.followers[1].pose
    data = yaml.safe_load(SCENARIO.read_text())
    data["external"]["robots"] = {
        "leader": {"namespace": "tb3_0", "odom_origin": [0, 0, 0]},
        "follower_1": {"odom": "/odom"},
    }
    custom = scenario_from_dict(data, SCENARIO)
    assert custom.external_robot("leader").odom_topic == "/tb3_0/odom"
    assert custom.external_robot("leader").odom_origin == (0.0, 0.0, 0.0)
    assert custom.external_robot("follower_1").odom_topic == "/odom"
    assert leader.cmd_vel_type == "Twist"  # the default


@pytest.mark.parametrize(
    "section, message",
    [
        ({"robots": {"robot_9": {}}}, "external.robots.robot_9: unknown robot"),
        ({"robots": {"leader": {"cmd_vel": "cmd vel"}}}, "external.robots.leader.cmd_vel: expected a topic name"),
        ({"robots": {"follower_1": {"namespace": "leader"}}}, "/leader/odom is also leader's"),
        (
            {"robots": {"leader": {"odom_origin": [1, 2]}}},
            r"external.robots.leader.odom_origin: expected \[x, y, heading\]",
        ),
        ({"odom_loss": 0.2}, "external.odom_loss: expected more than safety.odom_timeout"),
        (
            {"robots": {"leader": {"cmd_vel_type": "Twist2"}}},
            "external.robots.leader.cmd_vel_type: expected one of Twist, TwistStamped, got 'Twist2'",
        ),
    ],
)
def test_external_section_errors_name_the_field(section, message):
    data = yaml.safe_load(SCENARIO.read_text())
    data["external"] = section
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data, SCENARIO)


def test_options_that_do_not_go_with_external_robots(tmp_path):
    result = subprocess.run(
        [str(CMAS), "run", "--external-robots", "--speed", "0", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1 and "--external-robots" in result.stderr and "--speed 0" in result.stderr
    assert not (tmp_path / "x").exists()


# -- a robot needs numpy and the message packages only -----------------------------------------
BLOCK_SOLVERS = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("cvxpy", "clarabel", "scs"):
            raise ImportError("no solver on this robot: " + name)
sys.meta_path.insert(0, Block())
"""


def test_the_stop_sends_its_own_zero_only_where_an_agent_did_not_finish(tmp_path):
    """stop_external: the link's first zero command goes to the robots whose agent crashed, not to
    one whose teardown hung after its data was flushed (its own zero sent and counted: the link's
    would be in the bag but in no node's counts, 'unsent', and the run degraded); the last goes
    to every robot."""
    from cmas_tools.launch.external import stop_external
    from cmas_tools.launch.processes import Child

    def child(robot: str, code: str) -> Child:
        process = subprocess.Popen([sys.executable, "-c", code])
        process.wait()
        return Child(robot, process, tmp_path / f"{robot}.log", nodes=(f"/{robot}/controller",))

    class Link:
        def __init__(self):
            self.calls: list = []

        def stop_robots(self, robots=None):
            self.calls.append(robots)

    hung = "import os, signal; os.kill(os.getpid(), signal.SIGALRM)"  # runner.TEARDOWN_TIMED_OUT
    children = [child("leader", "pass"), child("follower_1", hung), child("follower_2", "raise SystemExit(1)")]
    link = Link()
    stop_external(children, None, link)
    assert link.calls == [["follower_2"], None]


def test_the_leader_verifies_a_gain_file_without_any_solver(tmp_path):
    """What the leader node does at start (make_controller: load, re-check the certificate with
    numpy) with cvxpy, clarabel and scs impossible to import; a file whose certificate does not
    hold is refused there too."""
    gains = REPO_ROOT / "ros2_ws/src/cmas_leader/gains/bounded.json"
    data = json.loads(gains.read_text())
    data["certificate"]["Q"] = [[-v for v in row] for row in data["certificate"]["Q"]]  # not positive definite
    from cmas_leader.gainfile import content_hash

    data.pop("sha256", None)
    data["sha256"] = content_hash(data)
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(data))
    script = (
        BLOCK_SOLVERS
        + f"""
from cmas_leader.controllers import make_controller
from cmas_leader.gainfile import verify
assert verify({str(gains)!r}).passed
make_controller("convex", {str(gains)!r})
try:
    make_controller("convex", {str(broken)!r})
except ValueError as exc:
    print("refused:", str(exc).splitlines()[0])
else:
    raise SystemExit("a broken certificate was accepted")
assert not any(m.split(".")[0] in ("cvxpy", "clarabel", "scs") for m in sys.modules)
print("verified without solvers")
"""
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "verified without solvers" in result.stdout and "refused:" in result.stdout


# -- the team beside a stand-in for external robots ---------------------------------------------


class Robots:
    """The stand-in process, and a listener with the usual default QoS on every robot's cmd_vel
    (the last command each robot received, as its driver would)."""

    def __init__(self, tmp_path: Path, context, executor):
        from geometry_msgs.msg import Twist

        self.log = tmp_path / "standin.log"
        with open(self.log, "w") as out:
            self.process = subprocess.Popen(
                [sys.executable, str(STANDIN), *ROBOTS, "--rate", "100"],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=os.environ.copy(),
            )
        self.node = __import__("rclpy").create_node("robot_driver_listener", context=context)
        self.last: dict[str, tuple[float, float]] = {}
        self.count = {r: 0 for r in ROBOTS}
        for robot in ROBOTS:

            def on_cmd(msg: Twist, robot=robot) -> None:
                self.last[robot] = (msg.linear.x, msg.angular.z)
                self.count[robot] += 1

            self.node.create_subscription(Twist, f"/{robot}/cmd_vel", on_cmd, 10)
        executor.add_node(self.node)
        self.executor = executor

    def spin_while(self, proc: subprocess.Popen, timeout: float, until=None) -> None:
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if until is not None and until():
                return
        if proc.poll() is None and until is None:
            proc.kill()
            pytest.fail("cmas run did not end")

    def settle(self, seconds: float = 1.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()


def start_run(tmp_path: Path, domain_id: int, duration: float) -> tuple[subprocess.Popen, Path, Path]:
    out, log = tmp_path / "run", tmp_path / "run.log"
    command = [str(CMAS), "run", "--scenario", str(SCENARIO), "--external-robots", "--duration", str(duration)]
    command += ["--domain-id", str(domain_id), "--out", str(out), "--progress", "off"]
    with open(log, "w") as handle:
        proc = subprocess.Popen(command, stdout=handle, stderr=subprocess.STDOUT, text=True)
    return proc, out, log


def started(log: Path) -> bool:
    return "run: started beside external robots" in log.read_text()


@pytest.fixture
def robots(tmp_path, ros_context, executor):
    r = Robots(tmp_path, ros_context, executor)
    yield r
    r.stop()


@pytest.mark.ros
@pytest.mark.processes
def test_the_team_converges_beside_external_robots_and_leaves_them_stopped(tmp_path, domain_id, robots):
    proc, out, log = start_run(tmp_path, domain_id, duration=8)
    robots.spin_while(proc, timeout=240)
    robots.settle()
    text = log.read_text()
    assert proc.returncode == 0, text
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]["reasons"]
    leader = metrics["leader"]
    assert leader["initial_position_error"] > 0.1 and leader["final_position_error"] < 0.01, leader
    for follower in ("follower_1", "follower_2"):
        f = metrics["followers"][follower]
        assert abs(f["final_speed_error"]) < 0.01, f  # consensus on the leader's speed
        assert abs(f["heading_lag"] - f["predicted_heading_lag"]) < 0.02, f  # and on its heading, lag as predicted
        assert f["speed_settling_time"] is not None and f["heading_settling_time"] is not None
    assert robots.last == dict.fromkeys(ROBOTS, (0.0, 0.0)), "every robot is left with a zero command"
    assert all(n > 100 for n in robots.count.values()), "a default-QoS subscriber hears the commands"
    params = yaml.safe_load((out / "bag" / "run" / "params.yaml").read_text())
    assert "/simulator" not in params and params["/leader/controller"]["ros__parameters"]["use_sim_time"] is False
    recorded = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {t["topic_metadata"]["name"] for t in recorded["topics_with_message_count"]}
    assert "/clock" not in topics and {f"/{r}/odom" for r in ROBOTS} <= topics

    report = subprocess.run([str(CMAS), "report", str(out / "bag")], capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr
    assert list((out / "bag" / "report").glob("*.png")), "cmas report draws the run's figures"
    from support import next_domain_id

    replay = subprocess.run(
        [str(CMAS), "replay", str(out / "bag"), "--rate", "8", "--domain-id", str(next_domain_id())],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert replay.returncode == 0, replay.stderr
    assert "published" in replay.stdout


@pytest.mark.ros
@pytest.mark.processes
def test_ctrl_c_leaves_every_robot_with_a_zero_command(tmp_path, domain_id, robots):
    proc, out, log = start_run(tmp_path, domain_id, duration=60)
    robots.spin_while(proc, timeout=120, until=lambda: started(log))
    assert started(log), log.read_text()
    robots.settle(2.0)
    assert all(robots.last.get(r, (0.0, 0.0))[0] != 0.0 for r in ("leader",)), "the leader drives"
    proc.send_signal(signal.SIGINT)
    robots.spin_while(proc, timeout=120)
    robots.settle()
    assert proc.returncode == 130, log.read_text()
    assert robots.last == dict.fromkeys(ROBOTS, (0.0, 0.0)), "every robot is left with a zero command"
    assert json.loads((out / "bag" / "metrics.json").read_text())["status"] == "interrupted"


@pytest.mark.ros
@pytest.mark.processes
def test_the_external_process_dying_ends_the_run_failed_with_the_robots_stopped(tmp_path, domain_id, robots):
    proc, out, log = start_run(tmp_path, domain_id, duration=60)
    robots.spin_while(proc, timeout=120, until=lambda: started(log))
    assert started(log), log.read_text()
    robots.settle(2.0)
    robots.process.send_signal(signal.SIGKILL)  # the external simulator is gone
    robots.process.wait()
    robots.spin_while(proc, timeout=120)
    robots.settle()
    text = log.read_text()
    assert proc.returncode == 2, text
    assert "the robots' odometry stopped" in text and "silent for" in text, text
    assert robots.last == dict.fromkeys(ROBOTS, (0.0, 0.0)), "every robot is left with a zero command"
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "failed"
    stats = {r: json.loads((out / "stats" / f"{r}.json").read_text()) for r in ROBOTS}
    assert all(s["watchdog_stops"] == 1 for s in stats.values()), "each agent stopped its robot itself first"


@pytest.mark.ros
@pytest.mark.processes
def test_the_team_wide_stop_from_another_node_stops_every_robot_and_ends_the_run(tmp_path, domain_id, robots):
    """A std_msgs/Empty on /cmas/stop from a node of its own (any host's would do): every agent sends
    its robot a zero command and decides nothing more, cmas run ends the run stopped (exit 2), the
    bag records the stop and the summary says who stopped when."""
    from std_msgs.msg import Empty

    proc, out, log = start_run(tmp_path, domain_id, duration=60)
    robots.spin_while(proc, timeout=120, until=lambda: started(log))
    assert started(log), log.read_text()
    robots.settle(2.0)
    assert robots.last["leader"][0] != 0.0, "the leader drives"
    stop = robots.node.create_publisher(Empty, "/cmas/stop", 10)
    listening = len(ROBOTS) + 2  # the agents, the recorder, cmas run
    robots.spin_while(proc, timeout=30, until=lambda: stop.get_subscription_count() >= listening)
    assert stop.get_subscription_count() >= listening
    stop.publish(Empty())
    robots.spin_while(proc, timeout=120)
    robots.settle()
    text = log.read_text()
    assert proc.returncode == 2, text
    assert "run: team stop on /cmas/stop" in text and "run: status: stopped" in text and "leader at t=" in text
    assert robots.last == dict.fromkeys(ROBOTS, (0.0, 0.0)), "every robot is left with a zero command"
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and set(metrics["health"]["team_stop"]) == set(ROBOTS)
    # the stop is in the bag, and each agent's and cmas run's sending it on
    assert metrics["recording"]["recorded"]["/cmas/stop"] == 1 + len(ROBOTS) + 1
    stops = {r: json.loads((out / "stats" / f"{r}.json").read_text())["team_stop"] for r in ROBOTS}
    assert all(t is not None and 0.0 < t < 60.0 for t in stops.values()), stops
