"""A whole team in one process for a test: the simulator, the leader and every follower as nodes
of one context, with the parameters ``cmas run`` would give their processes
(tests/tools/test_mission_inprocess.py)."""

from __future__ import annotations

from pathlib import Path

from cmas_follower.follower_node import FollowerNode
from cmas_leader.leader_node import LeaderNode
from cmas_sim.sim_node import SimulatorNode
from cmas_tools.launch.parameters import as_parameter_overrides, node_parameters
from cmas_tools.scenario import Scenario


def build_team(
    scenario: Scenario,
    context,
    out: Path,
    gains: Path | None = None,
    duration: float | None = None,
    speed: float = 0.0,
    controller: str | None = None,
    allow_uncertified: bool = False,
):
    """(simulator, leader, followers) nodes on ``context``; the simulator waits for ``start()``."""

    params = node_parameters(
        scenario,
        out,
        gains if gains is not None else scenario.leader.gains,
        scenario.check_duration(duration),
        speed,
        controller,
        allow_uncertified,
    )

    def overrides(name):
        return as_parameter_overrides(params[name]["ros__parameters"])

    simulator = SimulatorNode(context=context, parameter_overrides=overrides("/simulator"))
    leader = LeaderNode(
        context=context,
        namespace=f"/{scenario.leader.id}",
        parameter_overrides=overrides(f"/{scenario.leader.id}/controller"),
    )
    followers = [
        FollowerNode(context=context, namespace=f"/{f.id}", parameter_overrides=overrides(f"/{f.id}/controller"))
        for f in scenario.followers
    ]
    return simulator, leader, followers
