"""Gains whose scheduling box misses the mission's reference are refused before anything runs.

The gain file under test is synthesized here for v_r in [0.3, 0.5] (the shipped repaired config
with the v_r bounds changed); the paper's reference runs at v_r = 0.2 m/s.
"""

import json
import math

import numpy as np
import pytest
import yaml
from support import GAINS, SYNTHESIS_CONFIGS

from cmas_leader.controllers import make_controller
from cmas_leader.gainfile import gainfile_data, write_gainfile
from cmas_leader.qlpv import BOX_TOLERANCE, PAPER_SPACE, SchedulingSpace
from cmas_leader.scheduling_fit import (
    SchedulingFitError,
    check_scheduling_fit,
    mission_span,
    scheduling_misfits,
)
from cmas_leader.synthesis import Certified, config_from_mapping, synthesize
from cmas_leader.trajectories import Circle, Lemniscate, WaypointPath

#: the paper scenario's reference (scenarios/paper.yaml) and its one-lap mission
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)
PAPER_DURATION = 62.83


@pytest.fixture(scope="module")
def fast_gains(tmp_path_factory):
    """A certified gain file for v_r in [0.3, 0.5] (synthesized once for this module)."""
    config = yaml.safe_load((SYNTHESIS_CONFIGS / "repaired.yaml").read_text())
    config["scheduling"]["v_r"] = [0.3, 0.5]
    outcome = synthesize(config_from_mapping(config, "repaired.yaml with v_r in [0.3, 0.5]"))
    assert isinstance(outcome, Certified), outcome.render()
    path = tmp_path_factory.mktemp("fast") / "fast.json"
    write_gainfile(path, gainfile_data(outcome, "tests/leader/test_scheduling_fit.py"))
    assert json.loads(path.read_text())["bounds"][1] == [0.3, 0.5]
    return path


def test_gains_for_faster_references_are_refused_on_the_paper_scenario(fast_gains):
    with pytest.raises(SchedulingFitError) as refused:
        make_controller("convex", str(fast_gains), reference=PAPER_CIRCLE, duration=PAPER_DURATION)
    message = str(refused.value)
    assert message == (
        f"gain file {fast_gains}: scheduling variable v_r: the reference needs [0.2, 0.2] m/s, "
        "the gains cover [0.3, 0.5] (clipped all run); pass --allow-clipping (leader parameter "
        "allow_clipping) to run anyway"
    )
    assert "\n" not in message and "omega_r" not in message  # omega_r = 0.1 rad/s is in the box


def test_allow_clipping_runs_them_with_a_warning(fast_gains):
    law, warnings = make_controller(
        "convex", str(fast_gains), reference=PAPER_CIRCLE, duration=PAPER_DURATION, allow_clipping=True
    )
    assert law.name == "convex"
    assert len(warnings) == 1 and "v_r" in warnings[0] and "[0.3, 0.5]" in warnings[0]
    out = law.command(np.array([2.0, 0.0, math.pi / 2]), PAPER_CIRCLE.sample(0.0))
    assert out.zeta_clipped  # what the check foresaw: v_r = 0.2 is clipped to 0.3


def test_without_a_reference_nothing_is_checked(fast_gains):
    law, warnings = make_controller("convex", str(fast_gains))
    assert law.name == "convex" and warnings == []


def test_the_shipped_gains_fit_the_paper_reference_rounding_included():
    """v_r = 0.2 sits on the box's edge and computes as 0.2 + 3e-17 at some instants: no excursion."""
    ts = np.linspace(0, 63, 3151)
    assert PAPER_CIRCLE.sample_many(ts).v.max() > 0.2  # the rounding is real
    for name in ("repaired", "bounded"):
        law, warnings = make_controller(
            "convex", str(GAINS / f"{name}.json"), reference=PAPER_CIRCLE, duration=PAPER_DURATION
        )
        assert warnings == []
        for t in ts:
            ref = PAPER_CIRCLE.sample(t)
            law.command(ref.pose, ref)
        assert law.clip_report()["clipped_v_r"] == 0  # the controller's count agrees


def test_a_waypoint_path_at_the_box_edge_speed_fits_despite_its_ripple():
    path = WaypointPath([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]], speed=0.2, closed=True)
    assert path.sample_many(np.linspace(0, path.period, 5001)).v.max() > 0.2 + 1e-8
    repaired_box = SchedulingSpace(
        PAPER_SPACE.names, np.array(json.loads((GAINS / "repaired.json").read_text())["bounds"])
    )
    assert scheduling_misfits(repaired_box, path, None) == []


def test_a_partial_excursion_is_named_with_its_share_of_the_run():
    """A figure-eight turns faster at its ends than a box of |omega_r| <= 0.3 allows."""
    eight = Lemniscate(width=4.0, height=2.0, period=30.0)
    omega = eight.sample_many(np.linspace(0.0, 30.0, 6001)).omega
    space = SchedulingSpace(("omega_r", "v_r", "e_c"), np.array([[-0.3, 0.3], [0.05, 1.0], [0.1, 1.0]]))
    (misfit,) = scheduling_misfits(space, eight, 30.0)
    assert misfit.variable == "omega_r" and misfit.covered == (-0.3, 0.3)
    assert misfit.needed[0] == pytest.approx(omega.min(), rel=1e-3)
    assert misfit.needed[1] == pytest.approx(omega.max(), rel=1e-3)
    assert misfit.fraction_outside == pytest.approx(np.mean(np.abs(omega) > 0.3), abs=2e-3)
    assert 0 < misfit.fraction_outside < 1
    assert f"clipped {100 * misfit.fraction_outside:.3g} % of the run" in misfit.describe()
    warnings = check_scheduling_fit(space, eight, 30.0, "g.json", allow_clipping=True)
    assert warnings == [f"gain file g.json: running with zeta clipped: {misfit.describe()}"]


def test_an_open_path_at_rest_after_its_end_leaves_a_box_above_zero():
    """After its last waypoint an open path is at rest (v_r = 0): a longer mission needs v_r = 0."""
    path = WaypointPath([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]], speed=0.2, closed=False)
    assert scheduling_misfits(PAPER_SPACE, path, None) == []  # v_r in [0, 0.2] holds 0
    repaired_box = SchedulingSpace(
        PAPER_SPACE.names, np.array(json.loads((GAINS / "repaired.json").read_text())["bounds"])
    )
    (misfit,) = scheduling_misfits(repaired_box, path, path.duration + 10.0)
    assert misfit.variable == "v_r" and misfit.needed[0] == 0.0
    assert misfit.fraction_outside == pytest.approx(10.0 / (path.duration + 10.0), abs=1e-3)


def test_mission_span_defaults_and_bad_durations():
    assert mission_span(PAPER_CIRCLE) == pytest.approx(PAPER_CIRCLE.period)
    assert mission_span(PAPER_CIRCLE, 5.0) == 5.0
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="duration: expected a positive number"):
            mission_span(PAPER_CIRCLE, bad)


@pytest.mark.ros
def test_the_leader_node_refuses_them_unless_its_allow_clipping_parameter_is_set(fast_gains, ros_context):
    from rclpy.parameter import Parameter

    from cmas_leader.leader_node import LeaderNode

    def leader(**extra):
        values = {
            "controller": "convex",
            "gains_file": str(fast_gains),
            "reference.type": "circle",
            "reference.radius": 2.0,
            "reference.speed": 0.2,
            **extra,
        }
        overrides = [Parameter(name, value=value) for name, value in values.items()]
        return LeaderNode(context=ros_context, namespace="/leader", parameter_overrides=overrides)

    with pytest.raises(
        SchedulingFitError, match=r"v_r: the reference needs \[0\.2, 0\.2\] m/s, the gains cover \[0\.3, 0\.5\]"
    ):
        leader()
    with pytest.raises(SchedulingFitError, match="clipped all run"):
        leader(duration=PAPER_DURATION)
    node = leader(allow_clipping=True, duration=PAPER_DURATION)
    try:
        assert node.controller.name == "convex"
    finally:
        node.destroy_node()


def test_the_box_tolerance_is_a_fraction_of_each_box_width():
    """Within BOX_TOLERANCE of the width outside is inside (rounding, ripple); beyond it is clipped."""
    space = SchedulingSpace(("omega_r", "v_r"), np.array([[-4.0, 4.0], [0.1, 0.2]]))
    inside = np.array([4.0 + 0.5 * BOX_TOLERANCE * 8.0, 0.1 - 0.5 * BOX_TOLERANCE * 0.1])
    outside = np.array([4.0 + 2.0 * BOX_TOLERANCE * 8.0, 0.1 - 2.0 * BOX_TOLERANCE * 0.1])
    np.testing.assert_array_equal(space.outside(inside), [False, False])
    np.testing.assert_array_equal(space.outside(outside), [True, True])
    np.testing.assert_array_equal(space.memberships(outside)[1], [True, True])
    np.testing.assert_array_equal(space.clip(inside)[1], [False, False])
    np.testing.assert_allclose(space.clip(inside)[0], [4.0, 0.1])  # the law still uses the box's edge
