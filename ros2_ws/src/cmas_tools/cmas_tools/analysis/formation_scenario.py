"""The formation team offline of a scenario (ROS-free): :func:`formation_setup` maps a
``protocol: formation`` scenario (its places, graph, start, limits, safety filter and, for a team
of different robots, each robot's footprint and limits) onto a
:class:`~cmas_tools.analysis.formation_offline.FormationSetup` (``cmas sweep`` over a formation
scenario)."""

from __future__ import annotations

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.safety_layer import TeamBodies
from cmas_tools.analysis.formation_offline import FormationSetup

__all__ = ["formation_setup"]


def formation_setup(scenario, duration: float | None = None) -> FormationSetup:
    """The formation mission of a scenario (``protocol: formation``, a counter-clockwise circle
    reference, Kanayama's leader at its default gains, finite limits), for the team offline: its
    places, graph, start, limits and safety filter; the sensor's ``sensing_delay`` and
    ``sensing_loss`` become the delay and loss of every message (the offline team's filter works on
    the states of its network). ValueError naming what does not map."""
    team, reference = scenario.team, scenario.reference
    scenario.check_unicycles("the formation team offline")
    if not team.formation:
        raise ValueError(f"{scenario.path}: protocol: expected formation for the formation team offline")
    if reference.get("type") != "circle" or reference.get("direction", 1) != 1:
        raise ValueError(f"{scenario.path}: reference: the formation team offline runs a counter-clockwise circle")
    if scenario.v_max is None or scenario.omega_max is None:
        raise ValueError(f"{scenario.path}: limits: the formation team offline needs finite v_max and omega_max")
    safety = team.safety
    options = {}
    if safety is not None:
        options = {
            "min_distance": safety.min_distance,
            "footprint": safety.footprint,
            "sensing_range": safety.sensing_range,
            "localization_error": safety.localization_error,
            "obstacles": safety.obstacles,
            "arena": safety.arena,
            "deadlock_breaker": safety.deadlock_breaker,
            "delay": safety.sensing_delay,
            "loss": safety.sensing_loss,
            "seed": safety.sensing_seed,
            "safety_options": {
                "look_ahead": safety.look_ahead,
                "look_aside": safety.look_aside,
                "barrier_gain": safety.barrier_gain,
            },
        }
    centre = reference.get("center", (0.0, 0.0))
    return FormationSetup(
        np.array([team.places[f.id] for f in scenario.followers]),
        scenario.graph(),
        np.array(scenario.initial_poses),
        duration=scenario.duration if duration is None else duration,
        radius=float(reference.get("radius", 2.0)),
        speed=float(reference.get("speed", 0.2)),
        centre=(float(centre[0]), float(centre[1])),
        reference_phase=float(reference.get("start_phase", 0.0)),
        period=1.0 / scenario.control_rate,
        limits=ActuatorLimits(scenario.v_max, scenario.omega_max),
        safety=safety is not None,
        observer_gain=team.observer_gain,
        timeout=scenario.safety["neighbour_timeout"],
        bodies=_bodies(scenario),
        **options,
    )


def _bodies(scenario) -> TeamBodies | None:
    """A team of different robots' footprints and limits, agents "0" (the leader) to "N"."""
    bodies, team = scenario.team.bodies, scenario.team
    if not bodies:
        return None
    robots = scenario.robot_ids
    return TeamBodies(
        tuple(str(a) for a in range(len(robots))),
        tuple(bodies[r].footprint for r in robots),
        tuple(float(bodies[r].limits.v_max) for r in robots),
        tuple(float(bodies[r].limits.omega_max) for r in robots),
        team.footprint,
    )
