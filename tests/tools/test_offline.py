"""Offline closed-loop simulator: sampling semantics, Kanayama on the paper scenario, limits;
``cmas offline``: gains that do not fit the reference, the figures as time RMS."""

import json
import math

import numpy as np
import pytest
import yaml
from support import GAINS, SCENARIOS, SYNTHESIS_CONFIGS

from cmas_common.actuators import ActuatorLimits
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import gainfile_data, load_gains, write_gainfile
from cmas_leader.kanayama import KanayamaController
from cmas_leader.synthesis import Certified, config_from_mapping, synthesize
from cmas_leader.tracking import ControlOutput, tracking_error
from cmas_leader.trajectories import Circle
from cmas_tools.analysis.offline import simulate_tracking
from cmas_tools.commands.offline import main as offline_main
from cmas_tools.commands.offline import offline_leader_run, offline_summary
from cmas_tools.scenario import load_scenario

PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)
PAPER_START = (2.0, 2.0, math.pi / 2)
BURGER = ActuatorLimits(0.22, 2.84)


class Recording:
    """A stand-in controller: fixed (v, omega) or pure feedforward, remembering what it saw."""

    name = "stand-in"

    def __init__(self, fixed=None):
        self.fixed = fixed
        self.seen = []

    def command(self, pose, ref):
        self.seen.append((np.array(pose), ref))
        v, omega = self.fixed if self.fixed is not None else (ref.v, ref.omega)
        error = tracking_error(pose, ref)
        return ControlOutput(v=v, omega=omega, error=error, u_b=np.array([v - ref.v * error[3], omega - ref.omega]))


def test_controller_sees_pose_and_reference_at_each_control_instant():
    stand_in = Recording(fixed=(0.3, 0.5))
    run = simulate_tracking(stand_in, PAPER_CIRCLE, (0.0, 0.0, 0.0), duration=1.0, control_rate=10, physics_rate=100)
    np.testing.assert_allclose(run.t, np.arange(11) / 10)
    assert len(stand_in.seen) == len(run.t)
    for k, (pose, ref) in enumerate(stand_in.seen):
        np.testing.assert_array_equal(pose, run.pose[k])
        assert ref == PAPER_CIRCLE.sample(run.t[k])
    # a constant command is integrated as the exact arc (RK4 error only)
    r = 0.3 / 0.5
    np.testing.assert_allclose(run.pose[-1], [r * math.sin(0.5), r * (1 - math.cos(0.5)), 0.5], atol=1e-10)


def test_command_is_held_between_control_instants():
    # a controller that turns only at t = 0: the turn must last one control period exactly
    class TurnOnce(Recording):
        def command(self, pose, ref):
            out = super().command(pose, ref)
            turn = 1.0 if len(self.seen) == 1 else 0.0
            return ControlOutput(v=0.0, omega=turn, error=out.error, u_b=out.u_b)

    run = simulate_tracking(TurnOnce(), PAPER_CIRCLE, (0.0, 0.0, 0.0), duration=1.0, control_rate=20, physics_rate=200)
    np.testing.assert_allclose(run.pose[1:, 2], 1.0 / 20)


def test_feedforward_from_the_reference_start_tracks_exactly():
    run = simulate_tracking(Recording(), PAPER_CIRCLE, PAPER_CIRCLE.sample(0.0).pose, duration=PAPER_CIRCLE.period)
    assert np.max(np.abs(run.world_error)) < 1e-6


def test_kanayama_converges_from_the_paper_initial_condition():
    run = simulate_tracking(KanayamaController(), PAPER_CIRCLE, PAPER_START, duration=PAPER_CIRCLE.period)
    distance = np.hypot(*run.world_error.T)
    assert distance[0] == pytest.approx(2.0)
    after_transient = run.t >= 15.0
    assert np.max(distance[after_transient]) < 1e-3
    assert distance[-1] < 1e-6
    heading_error = np.arctan2(run.error[:, 2], run.error[:, 3])
    assert abs(heading_error[-1]) < 1e-6
    # the error shrinks: each 10 s window's worst error is below the previous one's (until it
    # reaches rounding level, around t = 40 s)
    windows = [np.max(distance[(run.t >= a) & (run.t < a + 10)]) for a in range(0, 40, 10)]
    assert all(later < earlier for earlier, later in zip(windows, windows[1:]))


def test_with_limits_commands_never_exceed_them_and_kanayama_still_converges():
    run = simulate_tracking(
        KanayamaController(), PAPER_CIRCLE, PAPER_START, duration=PAPER_CIRCLE.period, limits=BURGER
    )
    assert np.max(np.abs(run.command[:, 0])) <= BURGER.v_max
    assert np.max(np.abs(run.command[:, 1])) <= BURGER.omega_max
    # the limits were active (the raw law asked for more), so the check above means something
    assert np.max(np.abs(run.command_raw[:, 0])) > BURGER.v_max
    assert np.max(np.abs(run.command_raw[:, 1])) > BURGER.omega_max
    saturated = np.any(run.command != run.command_raw, axis=1)
    np.testing.assert_array_equal(run.command[~saturated], run.command_raw[~saturated])
    assert np.hypot(*run.world_error[-1]) < 1e-4


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="physics_rate: expected an integer multiple"):
        simulate_tracking(Recording(), PAPER_CIRCLE, PAPER_START, 1.0, control_rate=50, physics_rate=120)
    with pytest.raises(ValueError, match="duration: expected a positive number"):
        simulate_tracking(Recording(), PAPER_CIRCLE, PAPER_START, 0.0)
    with pytest.raises(ValueError, match="pose0: expected three finite numbers"):
        simulate_tracking(Recording(), PAPER_CIRCLE, (1.0, 2.0), 1.0)


# -- the convex law with the shipped gain files ------------------------------------------------


def convex(name):
    return ConvexController(load_gains(GAINS / name))


@pytest.mark.parametrize("limits", [None, BURGER], ids=["no limits", "Burger limits"])
def test_repaired_convex_gains_converge_from_the_paper_initial_condition(limits):
    run = simulate_tracking(
        convex("repaired.json"), PAPER_CIRCLE, PAPER_START, duration=PAPER_CIRCLE.period, limits=limits
    )
    distance = np.hypot(*run.world_error.T)
    assert distance[0] == pytest.approx(2.0)
    assert np.max(distance[run.t >= 20.0]) < 1e-5
    assert distance[-1] < 1e-9
    if limits is not None:
        assert np.max(np.abs(run.command[:, 0])) <= limits.v_max
        assert np.max(np.abs(run.command[:, 1])) <= limits.omega_max
        assert np.max(np.abs(run.command_raw[:, 1])) > limits.omega_max  # limits were active


# -- cmas offline: the gain file must fit the scenario's reference --------------------------------


@pytest.fixture(scope="module")
def fast_gains(tmp_path_factory):
    """A certified gain file for v_r in [0.3, 0.5] (the repaired config with v_r changed), synthesized once."""
    config = yaml.safe_load((SYNTHESIS_CONFIGS / "repaired.yaml").read_text())
    config["scheduling"]["v_r"] = [0.3, 0.5]
    outcome = synthesize(config_from_mapping(config, "repaired.yaml with v_r in [0.3, 0.5]"))
    assert isinstance(outcome, Certified), outcome.render()
    path = tmp_path_factory.mktemp("fast") / "fast.json"
    write_gainfile(path, gainfile_data(outcome, "tests/tools/test_offline.py"))
    return path


def test_cmas_offline_refuses_gains_that_do_not_fit_the_paper_reference(fast_gains, capsys):
    assert offline_main(["--scenario", "paper", "--gains", str(fast_gains)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        f"cmas offline: error: gain file {fast_gains}: scheduling variable v_r: the reference needs "
        "[0.2, 0.2] m/s, the gains cover [0.3, 0.5] (clipped all run); pass --allow-clipping (leader "
        "parameter allow_clipping) to run anyway\n"
    )


def test_cmas_offline_runs_them_with_allow_clipping_and_says_so(fast_gains, capsys):
    argv = ["--scenario", "paper", "--gains", str(fast_gains), "--duration", "2", "--allow-clipping", "--json"]
    assert offline_main(argv) == 0
    captured = capsys.readouterr()
    assert "offline: warning: gain file" in captured.err and "v_r" in captured.err and "[0.3, 0.5]" in captured.err
    assert json.loads(captured.out)["rms_x"] >= 0


def test_paper_figures_are_the_time_rms_of_the_run():
    """What ``cmas offline --scenario paper`` prints is the trapezoid time RMS of the run's error."""
    scenario = load_scenario(SCENARIOS / "paper.yaml")
    run = offline_leader_run(scenario)
    summary = offline_summary(run)
    error = run.world_error
    span = run.t[-1] - run.t[0]
    for axis, key in enumerate(("rms_x", "rms_y")):
        squares = error[:, axis] ** 2
        integral = float(np.sum(0.5 * (squares[1:] + squares[:-1]) * np.diff(run.t)))
        assert summary[key] == pytest.approx(math.sqrt(integral / span), rel=1e-12)
    assert summary["rms_y"] < math.sqrt(np.mean(error[:, 1] ** 2))  # the start-up sample no longer counts whole
