"""The whole team offline: leader, followers and graph simulated without ROS, batched across runs.

What a parameter study runs. It does what a lockstep ``cmas run`` does, with the nodes' own core
modules and nothing else: the simulator's physics (:func:`cmas_sim.kinematics.rk4_step` at the
physics rate, every command held for a control period, saturated by
:class:`cmas_common.actuators.ActuatorLimits`, the odometry noise of ``noise:`` drawn as the
simulator draws it), what a node sees (:mod:`cmas_common.wire`: the time read back from a
nanosecond stamp, the heading from a planar quaternion, unwrapped as
:class:`cmas_common.angles.HeadingUnwrapper` does; an agent's odometry delay as its
:class:`~cmas_common.delay_line.DelayLine`), the leader's law
(:meth:`ConvexController.command_batch` / :meth:`KanayamaController.command_batch` of the law
:func:`cmas_leader.controllers.make_controller` builds, as ``cmas offline`` does) and every
follower's decision (:class:`cmas_follower.consensus.TeamConsensus`, the arrays of
:func:`~cmas_follower.consensus.follower_decision`: the neighbour timeout, the stop while a source
is missing or stale, the exact speed update), the state messages through a scenario's
``network:`` and silences as a follower's inbound layer applies them, and a ``graph_schedule:``
as the followers switch. Every array is shaped (runs, robots, ...); each run of a batch equals
that run alone, robot by robot through the nodes' scalar functions, bit for bit.

A state published at step k is heard from step k + 1 on. What that convention means against a
ROS run, and how close the figures come, is measured in docs/benchmarks.md ("The team offline
against ROS runs").

- :mod:`.model`: the team of a scenario (:func:`team_model`) and what each run varies
  (:class:`RunSpec`, :func:`run_spec_of`);
- :mod:`.batch`: the lockstep loop (:func:`simulate_team`, :func:`simulate_team_batch`);
- :mod:`.odometry`: what each agent reads as its pose; :mod:`.network`: which state each
  follower holds at each decision;
- :mod:`.results`: the series (:class:`TeamBatch`) and the figures of ``metrics.json``
  (:func:`team_figures`).
"""

from cmas_tools.analysis.team_offline.batch import simulate_team, simulate_team_batch
from cmas_tools.analysis.team_offline.model import NO_NETWORK, RunSpec, TeamModel, run_spec_of, team_model
from cmas_tools.analysis.team_offline.results import FIGURE_KEYS, TeamBatch, TeamRun, figures_from_metrics, team_figures

__all__ = [
    "FIGURE_KEYS",
    "NO_NETWORK",
    "RunSpec",
    "TeamBatch",
    "TeamModel",
    "TeamRun",
    "figures_from_metrics",
    "run_spec_of",
    "simulate_team",
    "simulate_team_batch",
    "team_figures",
    "team_model",
]
