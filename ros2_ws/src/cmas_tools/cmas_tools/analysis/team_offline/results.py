"""What the team offline gives: a batch of runs' series (:class:`TeamBatch`, filled step by step by
:class:`Recorder`) and each run's figures as ``metrics.json`` gives them (:func:`team_figures`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmas_leader.tracking import ReferenceSample
from cmas_tools.analysis.offline import TrackingRun
from cmas_tools.analysis.team_offline.model import RunSpec, TeamModel
from cmas_tools.analysis.team_series import (
    AgentSeries,
    LeaderTracking,
    TeamSeries,
    consensus_summary,
    follower_metrics,
    leader_metrics,
    predicted_heading_lags,
)

#: The keys of ``metrics.json`` that :func:`team_figures` gives (the rest is about the ROS run).
FIGURE_KEYS = ("leader", "followers", "consensus", "duration")


@dataclass(frozen=True)
class TeamBatch:
    """R runs of a team, sampled at the n control instants; robots in ``robots`` order (the leader
    first), as each agent publishes them in its state.

    Attributes
    ----------
    t : (n,) the control instants (s), as the nodes read them.
    pose : (R, robots, n, 3) the pose each agent saw (x, y, unwrapped heading).
    command : (R, robots, n, 2) (v, omega) sent, after saturation (zero while a follower stands still).
    consensus : (R, robots, n, 2) the consensus heading and speed each agent published.
    status : (R, robots, n) int8, a code of :data:`cmas_follower.consensus.DECISION_STATUSES`
        (the leader's always 0).
    reference : (n, 5) the leader's reference x, y, heading, v, omega.
    error : (R, n, 4) the leader's [e_x, e_y, e_s, e_c]; feedback : (R, n, 2) its u_b;
    command_raw : (R, n, 2) its (v, omega) before saturation; zeta_clipped : (R, n).
    network : per run, one dict per edge of :attr:`TeamModel.edges` (``source``, ``target``,
        ``kind``, ``offered``, ``delivered``, ``dropped``, ``duplicated``, ``applied``,
        ``delay_p50``, ``delay_p99``: a follower node's ``Inbox.stats()``); None if no run of the
        batch has a network (an ideal run's entry is then none either).
    graph_switches : {follower: its node's ``graph_switches`` statistics} (``graph``, ``at``,
        ``applied``, ``changed``: the same in every run of a batch); None without a switching graph.
    """

    model: TeamModel
    runs: tuple[RunSpec, ...]
    t: np.ndarray
    pose: np.ndarray
    command: np.ndarray
    consensus: np.ndarray
    status: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    feedback: np.ndarray
    command_raw: np.ndarray
    zeta_clipped: np.ndarray
    network: tuple[list[dict], ...] | None = None
    graph_switches: dict[str, list[dict]] | None = None

    @property
    def robots(self) -> list[str]:
        return self.model.robot_ids

    @property
    def healthy(self) -> np.ndarray:
        """(R, robots, n) what each agent's state says: True unless it stood still."""
        return self.status == 0

    def __len__(self) -> int:
        return len(self.runs)

    def leader_run(self, r: int = 0) -> TrackingRun:
        """Run ``r``'s leader as :func:`~cmas_tools.analysis.offline.simulate_tracking` gives it."""
        m = self.model
        return TrackingRun(
            controller=m.controller.name,
            t=self.t,
            pose=self.pose[r, 0],
            reference=self.reference[:, :3],
            reference_velocity=self.reference[:, 3:],
            command=self.command[r, 0],
            command_raw=self.command_raw[r],
            error=self.error[r],
            zeta_clipped=self.zeta_clipped[r],
            control_rate=m.control_rate,
            physics_rate=m.physics_rate,
            limits=m.limits,
        )


@dataclass(frozen=True)
class TeamRun:
    """Run ``index`` of a :class:`TeamBatch` (what :func:`simulate_team_batch` returns per scenario)."""

    batch: TeamBatch
    index: int


def figures_from_metrics(metrics: dict) -> dict:
    """The part of a ROS run's ``metrics.json`` that :func:`team_figures` gives offline."""
    return {key: metrics[key] for key in FIGURE_KEYS if key in metrics}


def team_figures(batch: TeamBatch | TeamRun, r: int = 0) -> dict:
    """Run ``r``'s figures as ``cmas run``'s ``metrics.json`` gives them (:data:`FIGURE_KEYS`:
    ``leader``, ``followers``, ``consensus``, ``duration``), by
    :mod:`cmas_tools.analysis.team_series`' functions on the run's series, as a ROS run's. A
    :class:`TeamRun` names its batch and run itself."""
    if isinstance(batch, TeamRun):
        r = batch.index
        batch = batch.batch
    if not 0 <= r < len(batch):
        raise IndexError(f"run {r}: the batch holds runs 0..{len(batch) - 1}")
    m = batch.model
    agents = {
        robot: AgentSeries(
            robot, batch.t, batch.pose[r, i], batch.command[r, i], batch.consensus[r, i], batch.healthy[r, i]
        )
        for i, robot in enumerate(batch.robots)
    }
    tracking = LeaderTracking(
        batch.t,
        batch.reference,
        batch.error[r],
        batch.feedback[r],
        batch.command[r, 0],
        batch.zeta_clipped[r],
        m.controller.name,
    )
    team = TeamSeries(m.leader_id, agents, tracking)
    # as run_metrics.team_metrics does: the lag the graph predicts at the mean omega_r of the second half
    # (none for a switching graph: no one steady lag to predict)
    half = batch.t >= batch.t[0] + 0.5 * (batch.t[-1] - batch.t[0])
    predicted = None if m.switching else predicted_heading_lags(m.graph(), float(np.mean(batch.reference[half, 4])))
    followers = follower_metrics(team, predicted)
    return {
        "leader": leader_metrics(team),
        "followers": followers,
        "consensus": consensus_summary(followers),
        "duration": float(batch.t[-1] - batch.t[0]),
    }


def graph_switches(model: TeamModel, graphs: np.ndarray, t: np.ndarray) -> dict[str, list[dict]] | None:
    """Each follower's ``graph_switches`` as its node lists them in its statistics, from the
    graph in force at each instant (None without a schedule)."""
    if not model.switching:
        return None
    out: dict[str, list[dict]] = {}
    for f in model.followers:
        assert f.schedule is not None
        changes = np.flatnonzero(graphs[1:] != graphs[:-1]) + 1
        out[f.id] = [
            {
                "graph": int(graphs[k]),
                "at": f.schedule.starts[graphs[k]],
                "applied": float(t[k]),
                "changed": f.schedule.weights(graphs[k]) != f.schedule.weights(graphs[k - 1]),
            }
            for k in changes.tolist()
        ]
    return out


class Recorder:
    """The arrays of a batch, filled step by step (time-major, handed out as (R, robots, n, ...))."""

    def __init__(self, n: int, runs: int, robots: int):
        self.pose = np.empty((n, runs, robots, 3))
        self.command = np.empty((n, runs, robots, 2))
        self.consensus = np.empty((n, runs, robots, 2))
        self.status = np.zeros((n, runs, robots), dtype=np.int8)
        self.reference = np.empty((n, 5))
        self.error = np.empty((n, runs, 4))
        self.feedback = np.empty((n, runs, 2))
        self.command_raw = np.empty((n, runs, 2))
        self.zeta_clipped = np.zeros((n, runs), dtype=bool)

    def leader(self, k, r, sample: ReferenceSample, error, u_b, raw, clipped) -> None:
        self.reference[k] = sample.x, sample.y, sample.phi, sample.v, sample.omega
        self.error[k, r], self.feedback[k, r], self.command_raw[k, r], self.zeta_clipped[k, r] = (
            error,
            u_b,
            raw,
            clipped,
        )

    def agent(self, k, r, i, seen, command, consensus, code) -> None:
        self.pose[k, r, i], self.command[k, r, i], self.consensus[k, r, i] = seen, command, consensus
        self.status[k, r, i] = code

    def batch(
        self, model: TeamModel, runs: tuple[RunSpec, ...], t: np.ndarray, network=None, switches=None
    ) -> TeamBatch:
        def runs_first(a: np.ndarray, robots: bool = True) -> np.ndarray:
            return np.moveaxis(a, 0, 2 if robots else 1)

        return TeamBatch(
            model=model,
            runs=runs,
            t=t,
            pose=runs_first(self.pose),
            command=runs_first(self.command),
            consensus=runs_first(self.consensus),
            status=runs_first(self.status),
            reference=self.reference,
            error=runs_first(self.error, False),
            feedback=runs_first(self.feedback, False),
            command_raw=runs_first(self.command_raw, False),
            zeta_clipped=runs_first(self.zeta_clipped, False),
            network=network,
            graph_switches=switches,
        )
