"""Every number of a scenario has a physical range: one past it is a ScenarioError naming the
field, the range and the value, at load (before anything is spawned); the edge of each range,
and every shipped scenario, loads."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import pytest
import yaml
from support import SCENARIOS

from cmas_tools import scenario_fields as sc
from cmas_tools.scenario import ScenarioError, load_scenario, scenario_from_dict, shipped_scenarios

PAPER = SCENARIOS / "paper.yaml"
BASE = yaml.safe_load(PAPER.read_text())


def edited(edit: Callable[[dict], object], controller: str = "kanayama") -> dict:
    """The paper scenario changed by ``edit``, with the Kanayama law (no gain file to fit)."""
    data = copy.deepcopy(BASE)
    data["leader"]["controller"] = controller
    edit(data)
    return data


BAD: dict[str, tuple[Callable[[dict], object], str]] = {
    "reference-speed": (
        lambda d: d["reference"].update(speed=1.0e300),
        "reference.speed: expected a positive number up to 100 m/s, got 1e+300",
    ),
    "reference-radius": (
        lambda d: d["reference"].update(radius=1e308),
        "reference.radius: expected a positive number up to 1e+06 m, got 1e+308",
    ),
    "reference-center": (
        lambda d: d["reference"].update(center=[1e300, 0]),
        "reference.center[0]: expected a number in -1e+06..1e+06 m, got 1e+300",
    ),
    "reference-start-phase": (
        lambda d: d["reference"].update(start_phase=-1e300),
        "reference.start_phase: expected a number in -1000..1000 rad, got -1e+300",
    ),
    "waypoint": (
        lambda d: d.update(reference={"type": "waypoints", "waypoints": [[0, 0], [1e300, 0], [1, 1]]}),
        "reference.waypoints[1][0]: expected a number in -1e+06..1e+06 m, got 1e+300",
    ),
    "lemniscate-too-fast": (
        lambda d: d.update(reference={"type": "lemniscate", "period": 1e-6}),
        "reference: expected a path a robot can follow (speed at most 100 m/s, turn rate at most 100 rad/s), "
        "got a speed of 1.78e+07 m/s at t = 0 s",
    ),
    "circle-too-tight": (
        lambda d: d["reference"].update(radius=1e-9),
        "got a turn rate of 2e+08 rad/s at t = 0 s",
    ),
    "duration": (lambda d: d.update(duration=1e300), "duration: expected a positive number up to 86400 s, got 1e+300"),
    "leader-pose": (
        lambda d: d["leader"].update(pose=[1e308, 0, 0]),
        "leader.pose[0]: expected a number in -1e+06..1e+06 m (x), got 1e+308",
    ),
    "follower-heading": (
        lambda d: d["followers"][2].update(pose=[0, 0, 1e300]),
        "followers[2].pose[2]: expected a number in -1000..1000 rad (heading), got 1e+300",
    ),
    "follower-speed": (
        lambda d: d["followers"][0].update(speed=-1e300),
        "followers[0].speed: expected a number in -100..100 m/s, got -1e+300",
    ),
    "leader-weight": (
        lambda d: d["followers"][0].update(leader_weight=1e300),
        "followers[0].leader_weight: expected a number in 0..1000, got 1e+300",
    ),
    "neighbour-weight": (
        lambda d: d["followers"][2].update(neighbours={"follower_1": 1001}),
        "followers[2].neighbours.follower_1: expected a positive number up to 1000, got 1001",
    ),
    "kanayama-gain": (
        lambda d: d["leader"].update(kanayama={"kx": 1e300}),
        "leader.kanayama.kx: expected a positive number up to 1000, got 1e+300",
    ),
    "v-max": (
        lambda d: d["limits"].update(v_max=1e3),
        "limits.v_max: expected a positive number up to 100 m/s, got 1000",
    ),
    "omega-max": (
        lambda d: d["limits"].update(omega_max=1e300),
        "limits.omega_max: expected a positive number up to 100 rad/s, got 1e+300",
    ),
    "position-noise": (
        lambda d: d["noise"].update(position_std=1e300),
        "noise.position_std: expected a number in 0..100 m, got 1e+300",
    ),
    "heading-noise": (
        lambda d: d["noise"].update(heading_std=4),
        "noise.heading_std: expected a number in 0..3.14159 rad, got 4",
    ),
    "timeout": (
        lambda d: d["safety"].update(neighbour_timeout=1e300),
        "safety.neighbour_timeout: expected a positive number up to 3600 s, got 1e+300",
    ),
    "odom-delay": (
        lambda d: d.update(robot_defaults={"odom_delay": 1e300}),
        "robot_defaults.odom_delay: expected a number in 0..3600 s, got 1e+300",
    ),
    "disturbance": (
        lambda d: d.update(robot_defaults={"disturbance": {"v_bias": 1e300}}),
        "robot_defaults.disturbance.v_bias: expected a number in -1e+06..1e+06, got 1e+300",
    ),
    "network-delay": (
        lambda d: d.update(network={"default": {"delay": {"model": "fixed", "value": 1e300}}}),
        "network.default.delay.value: expected a number in 0..1e+06, got 1e+300",
    ),
    "fault-time": (
        lambda d: d.update(faults=[{"kill": "follower_1", "at": 1e300}]),
        "faults[0].at: expected a number in 0..86400 s, got 1e+300",
    ),
    "silence-end": (
        lambda d: d.update(faults=[{"silence": {"from": "leader", "to": "follower_1"}, "start": 1, "end": 1e300}]),
        "faults[0].end: expected a number in 0..86400 s, got 1e+300",
    ),
    "odom-origin": (
        lambda d: d.update(external={"robots": {"leader": {"odom_origin": [0, 1e300, 0]}}}),
        "external.robots.leader.odom_origin[1]: expected a number in -1e+06..1e+06 m (y), got 1e+300",
    ),
    "odom-wait": (
        lambda d: d.update(external={"odom_wait": 1e300}),
        "external.odom_wait: expected a positive number up to 3600 s, got 1e+300",
    ),
    "drive": (
        lambda d: d["limits"].update(v_accel_max=1e300),
        "limits.v_accel_max: expected a positive number up to 1000 m/s^2, got 1e+300",
    ),
    "clock-rate": (
        lambda d: d["rates"].update(clock=1e300),
        "rates.clock: expected a positive number up to 1000 Hz, got 1e+300",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_number_past_its_range_is_named_with_the_range(case):
    edit, message = BAD[case]
    with pytest.raises(ScenarioError) as refused:
        scenario_from_dict(edited(edit), PAPER)
    assert str(refused.value).startswith(f"{PAPER}: "), refused.value
    assert message in str(refused.value), refused.value


def test_the_edges_of_the_ranges_load():
    def edges(d: dict) -> None:
        d["duration"] = sc.MAX_DURATION / 1000  # a long mission loads (not a whole day: the test's time)
        d["followers"][0].update(pose=[sc.MAX_COORDINATE, -sc.MAX_COORDINATE, sc.MAX_ANGLE], speed=-sc.MAX_SPEED)
        d["followers"][1].update(leader_weight=sc.MAX_WEIGHT)
        d["followers"][2].update(neighbours={"follower_1": sc.MAX_WEIGHT})
        d["leader"]["kanayama"] = {"kx": sc.MAX_GAIN, "ky": sc.MAX_GAIN, "ktheta": sc.MAX_GAIN}
        d["limits"].update(v_max=sc.MAX_SPEED, omega_max=sc.MAX_TURN_RATE, omega_accel_max=sc.MAX_ACCELERATION)
        d["noise"].update(position_std=sc.MAX_POSITION_STD, heading_std=math.pi)
        d["safety"].update(odom_timeout=sc.MAX_WAIT, neighbour_timeout=sc.MAX_WAIT, cmd_timeout=sc.MAX_WAIT)
        d["reference"].update(radius=1.0, speed=sc.MAX_SPEED / 2, start_phase=-sc.MAX_ANGLE)  # 50 rad/s

    scenario = scenario_from_dict(edited(edges), PAPER)
    assert scenario.followers[0].pose == (1e6, -1e6, 1000.0) and scenario.followers[0].initial_speed == -100.0
    assert scenario.v_max == 100.0 and scenario.noise["heading_std"] == math.pi
    assert scenario.drive.omega_accel_max == 1000.0 and scenario.drive.v_accel_max is None


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_loads_and_reads_as_before(name):
    """The shipped files load, and their mappings are yaml.safe_load's to the bit."""
    scenario = load_scenario(name)
    assert scenario.raw == yaml.safe_load(scenario.path.read_text())
    assert repr(scenario.raw) == repr(yaml.safe_load(scenario.path.read_text()))


def test_a_duration_given_on_the_command_line_is_bounded_too():
    scenario = load_scenario("paper")
    assert scenario.check_duration(sc.MAX_DURATION) == sc.MAX_DURATION
    with pytest.raises(ScenarioError, match=r"^--duration: expected at most 86400 s \(one day\), got 1e\+09$"):
        scenario.check_duration(1e9)
