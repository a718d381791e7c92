"""``limits.v_accel_max`` / ``omega_accel_max``: the drives' accelerations reach the simulator, a
generated team keeps them, and every path that moves ideal unicycles (the offline leader and team,
the formation team offline, ``cmas certify``) refuses a scenario whose robots are more than that."""

from __future__ import annotations

import pytest
import yaml
from support import PAPER, SCENARIOS, assert_one_clear_error, in_process

from cmas_common.actuators import AccelerationLimits
from cmas_tools.analysis.formation_scenario import formation_setup
from cmas_tools.commands.certify import main as certify_main
from cmas_tools.commands.offline import main as offline_main
from cmas_tools.commands.scenario import main as scenario_main
from cmas_tools.launch.parameters import node_parameters
from cmas_tools.scenario import load_scenario

BURGER = SCENARIOS / "paper-burger.yaml"


def kinematic_copy(tmp_path, name: str = "ramped.yaml"):
    """paper-burger on the kinematic backend: the drives alone make it more than unicycles."""
    data = yaml.safe_load(BURGER.read_text())
    del data["simulator"]
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_drives_reach_the_simulator_and_nothing_else(tmp_path):
    burger = load_scenario(BURGER)
    assert burger.drive == AccelerationLimits(2.5, 3.2) and burger.simulator == "mujoco"
    params = node_parameters(burger, tmp_path, None, 1.0)
    simulator = params["/simulator"]["ros__parameters"]
    assert (simulator["v_accel_max"], simulator["omega_accel_max"]) == (2.5, 3.2)
    assert not any("accel" in key for key in params["/leader/controller"]["ros__parameters"])
    paper = node_parameters(load_scenario(PAPER), tmp_path, None, 1.0)["/simulator"]["ros__parameters"]
    assert (paper["v_accel_max"], paper["omega_accel_max"]) == (0.0, 0.0)
    assert not load_scenario(PAPER).drive.limited and load_scenario(PAPER).beyond_unicycles == ""


def test_the_offline_paths_and_the_certificate_refuse_robots_beyond_unicycles(tmp_path, capsys):
    ramped = kinematic_copy(tmp_path)
    for scenario, field in ((BURGER, "simulator: mujoco"), (ramped, "limits: the drives' accelerations")):
        for argv in (["--scenario", scenario], ["--team", "--scenario", scenario]):
            result = in_process(capsys, offline_main, *argv)
            assert result.returncode == 1
            assert_one_clear_error(result, "offline", scenario.name, field, "moves ideal unicycles", "cmas run")
        result = in_process(capsys, certify_main, "--scenario", scenario)
        assert result.returncode == 1
        assert_one_clear_error(result, "certify", field, "saturated inputs", "paper-limited")
    with pytest.raises(ValueError, match="limits: the drives' accelerations: the formation team offline moves"):
        formation_setup(load_scenario(ramped))


def test_a_generated_team_keeps_the_bases_drives_and_simulator(tmp_path, capsys):
    out = tmp_path / "burgers.yaml"
    result = in_process(
        capsys, scenario_main, "generate", "--followers", 3, "--graph", "chain", "--base", BURGER, "--out", out
    )
    assert result.returncode == 0, result.stderr
    team = load_scenario(out)
    assert team.drive == AccelerationLimits(2.5, 3.2)
    assert (team.simulator, team.friction) == ("mujoco", 1.0)
    plain = tmp_path / "plain.yaml"
    assert (
        in_process(capsys, scenario_main, "generate", "--followers", 3, "--graph", "chain", "--out", plain).returncode
        == 0
    )
    assert not load_scenario(plain).drive.limited and "simulator" not in yaml.safe_load(plain.read_text())
