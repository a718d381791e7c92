"""``cmas replay --check-controller`` on the team as a team: a formation run and a crossing run
(the formation protocol, the leader observer, every robot's command through the safety filter,
the deadlock breaker circulating) are checked agent by agent, bit for bit; a changed formation
gain, place or filter, or one altered command, is caught on the agent it concerns."""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import pytest
import yaml
from support import SCENARIOS, cmas, cmas_run, next_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.processes]

FORMATION = ["leader"] + [f"follower_{i}" for i in range(1, 6)]
CROSSING = ["leader"] + [f"follower_{i}" for i in range(1, 5)]


def lockstep_run(tmp_path_factory, scenario: str, duration: float) -> Path:
    out = tmp_path_factory.mktemp(scenario) / "run"
    result = cmas_run(
        out, "--scenario", SCENARIOS / f"{scenario}.yaml", "--duration", duration, "--speed", 0,
        "--domain-id", next_domain_id(),
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    return out / "bag"


@pytest.fixture(scope="module")
def formation_bag(tmp_path_factory) -> Path:
    """A 6 s lockstep run of scenarios/formation.yaml (one process)."""
    return lockstep_run(tmp_path_factory, "formation", 6)


@pytest.fixture(scope="module")
def crossing_bag(tmp_path_factory) -> Path:
    """A 6 s lockstep run of scenarios/crossing.yaml: the filter changes many commands, and the
    deadlock breaker circulates."""
    return lockstep_run(tmp_path_factory, "crossing", 6)


def check(bag: Path, tmp_path: Path) -> tuple[int, str, dict[str, dict]]:
    """``cmas replay BAG --check-controller --json``: exit code, output, robots by id."""
    report = tmp_path / "check.json"
    result = cmas("replay", bag, "--check-controller", "--json", report)
    robots = {r["robot"]: r for r in json.loads(report.read_text())["robots"]} if report.is_file() else {}
    return result.returncode, result.stdout + result.stderr, robots


def assert_reproduced(robot: dict) -> None:
    assert not robot["not_checked"] and robot["compared"] > 0, robot
    assert robot["max_abs_dv"] == 0.0 and robot["max_abs_domega"] == 0.0, robot  # bit for bit
    assert robot["max_abs_dstate"] == 0.0, robot  # the published estimate and consensus speed too


def with_parameters(bag: Path, target: Path, changes: dict[str, dict]) -> Path:
    """A copy of the bag folder whose run/params.yaml has ``changes`` {robot: {name: value}}."""
    shutil.copytree(bag, target)
    path = target / "run" / "params.yaml"
    params = yaml.safe_load(path.read_text())
    for robot, values in changes.items():
        node = params[f"/{robot}/controller"]["ros__parameters"]
        for name, value in values.items():
            *sections, last = name.split(".")
            for section in sections:
                node = node.setdefault(section, {})
            node[last] = value
    path.write_text(yaml.safe_dump(params))
    return target


def test_a_formation_run_is_checked_agent_by_agent_bit_for_bit(formation_bag, tmp_path):
    code, output, robots = check(formation_bag, tmp_path)
    assert code == 0 and "PASS" in output and "not checked" not in output, output
    assert list(robots) == FORMATION
    for robot in robots.values():
        assert_reproduced(robot)
        assert robot["compared"] == 301, robot


def test_a_crossing_run_with_the_filter_acting_is_checked_bit_for_bit(crossing_bag, tmp_path):
    filters = json.loads((crossing_bag / "metrics.json").read_text())["safety"]["filters"]
    assert sum(f["changed"] for f in filters.values()) > 100 and max(f["circulating"] for f in filters.values()) > 0
    code, output, robots = check(crossing_bag, tmp_path)
    assert code == 0 and "PASS" in output and "not checked" not in output, output
    assert list(robots) == CROSSING
    for robot in robots.values():
        assert_reproduced(robot)


@pytest.mark.parametrize(
    ("scenario", "robot", "change"),
    [
        ("formation", "follower_3", {"formation_gains": [1.0, 26.0, 10.0]}),  # k_y, the tracker's
        ("formation", "follower_5", {"place": [-0.1854, 0.5716]}),  # two hops from the leader: 1 mm off
        ("crossing", "follower_2", {"safety.barrier_gain": 9.0}),  # the filter, where it binds
        ("crossing", "leader", {"safety.obstacles": [0.8, 0.05, 0.2]}),  # its filter, on an obstacle it adds
    ],
)
def test_a_changed_agent_is_caught_on_that_agent(scenario, robot, change, formation_bag, crossing_bag, tmp_path):
    bag = with_parameters(formation_bag if scenario == "formation" else crossing_bag, tmp_path / "bag", {robot: change})
    code, output, robots = check(bag, tmp_path)
    assert code == 2 and "FAIL" in output and "DIFFERS" in output, output
    changed = robots.pop(robot)
    assert max(changed["max_abs_dv"], changed["max_abs_domega"]) > 1e-6, changed
    for other in robots.values():  # they heard the recorded states: unchanged
        assert_reproduced(other)


def test_an_altered_follower_command_is_caught_at_its_instant(formation_bag, tmp_path):
    """One command of follower_4 (its 101st, t = 2 s) 1e-6 m/s faster than it was sent."""
    from mcap.reader import make_reader

    from cmas_tools.bag.writer import BagWriter

    (mcap_file,) = formation_bag.glob("*.mcap")
    target = tmp_path / "bag"
    writer = BagWriter(target)
    seen = 0
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        for channel in summary.channels.values():
            writer.add_topic(
                channel.topic,
                summary.schemas[channel.schema_id].name,
                channel.metadata.get("offered_qos_profiles", "[]"),
                channel.metadata.get("topic_type_hash", ""),
            )
        for _, channel, message in reader.iter_messages(log_time_order=True):
            data = bytes(message.data)
            if channel.topic == "/follower_4/cmd_vel":
                seen += 1
                if seen == 101:  # a Twist: linear.x right after the 4-byte encapsulation
                    data = data[:4] + struct.pack("<d", struct.unpack_from("<d", data, 4)[0] + 1e-6) + data[12:]
            writer.write(channel.topic, data, message.log_time, message.publish_time)
    writer.close()
    shutil.copytree(formation_bag / "run", target / "run")
    code, output, robots = check(target, tmp_path)
    assert code == 2 and "FAIL" in output, output
    altered = robots.pop("follower_4")
    assert altered["first_difference_t"] == pytest.approx(2.0) and altered["max_abs_dv"] == pytest.approx(1e-6)
    assert altered["max_abs_domega"] == 0.0, altered
    for other in robots.values():
        assert_reproduced(other)


def test_without_lockstep_the_filters_report_is_a_candidate_too(crossing_bag, tmp_path):
    """The crossing run read as if its agents had not been told of a lockstep source: each report
    of the surroundings is then a candidate, as a neighbour's state (the one stamped with the
    decision's time, sent before every command of its step, among them): still bit for bit."""
    params = yaml.safe_load((crossing_bag / "run" / "params.yaml").read_text())
    robots = [name.strip("/").split("/")[0] for name in params if name.endswith("/controller")]
    bag = with_parameters(crossing_bag, tmp_path / "bag", {robot: {"lockstep_source": False} for robot in robots})
    code, output, checked = check(bag, tmp_path)
    assert code == 0 and "not checked" not in output, output
    for robot in checked.values():
        assert_reproduced(robot)
