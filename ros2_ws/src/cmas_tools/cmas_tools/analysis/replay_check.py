"""Replay regression: fresh controllers fed a bag's inputs, compared with its recorded cmd_vel.

No DDS: the bag's odometry, states, surroundings and time drive, in process, the same code the
agents run, built from the parameters the nodes had (``run/params.yaml`` in the bag folder,
completed with the defaults of the nodes' parameter tables) and the leader's gain file
(``run/gains.json``, or another one to check a changed controller): the leader's controller
(:func:`cmas_leader.controllers.make_controller`), a follower's
:class:`cmas_follower.follower_core.FollowerCore` (Section 5's consensus, the leader observer,
the formation step: what the follower node decides with), the safety filter of
:func:`cmas_common.safety_layer.safety_layer_from_parameters`, in the decision rules of
:class:`cmas_common.agent_node.AgentNode` (one decision per control period, heading unwrapping,
refusal of non-finite odometry, a stop's zero command, then :func:`cmas_common.decisions.sent_command`:
actuator saturation, then the filter).

The leader's decision without the filter depends on its odometry only, so an unchanged leader
reproduces its recorded commands bit for bit. A follower's also depends on which neighbour
states it had received when its odometry arrived, which DDS delivery order decides and the bag
does not hold exactly. A state the follower used was sent before the follower sent its command,
and a follower only moves forward in each neighbour's sequence; so for each decision the check
takes, per neighbour, the newest state sent before the command or one of the two before it, or
else the one the previous decision used (nothing new delivered since), newest first, and keeps
the first combination that reproduces exactly (else within the tolerance) the recorded command,
status and published state — the consensus speed, and the leader estimate the agent shared,
which is its observer's state after the step and so pins which states the observer took — and,
in the paper protocol, the speed state v_i the next driving decision publishes (its
``consensus_speed``, which actuator saturation does not clip: under saturation several inputs
give the same command, and only v_i carries the choice forward). An agent with the safety filter
also depends on the report of its surroundings it held (``/<robot>/surroundings``, recorded): in
lockstep (every ``cmas run`` beside the simulator) it decides only once its step's own report
has come, so the check takes the report stamped with the decision's time; otherwise the report
is a candidate like a neighbour's state. Every combination is tried on a copy of the agent (its
observer, speed state and deadlock breaker carry the choice forward)
(:mod:`cmas_tools.analysis.replay_team`). An unchanged agent is reproduced exactly; a changed one
matches no candidate, and the check reports its difference against the nearest (the one that
reproduces the most recorded values exactly, then the smallest difference). A difference of the
published state counts as a command's does (``max_abs_dstate``). ``resolved_earlier`` counts the
decisions that used an earlier message than the newest one sent.

A follower on a switching graph (``graph_schedule``) is reweighted at the first decision in each
new graph, by its own core
(:meth:`cmas_follower.follower_core.FollowerCore.switch`); one behind an impaired network
(``network.*``) has its inbound layer rebuilt as the node builds it (the same seeded stream per
edge): the states that arrived since the last decision (the candidates) are offered to it, and
those due are taken, in release order. An agent with ``odom_delay`` decides on the pose its delay
line shows (:func:`cmas_tools.analysis.agent_frames.decision_instants`).

Beside external robots the filter avoids the other robots' states (``safety.state_sources``):
each robot's is one more channel of candidates (its healthy states heard, as the agent node hears
them).

**Not checked**, with the reason named (:func:`_beyond_the_check`): the safety filter on a range
scan (not recorded) or on robots the bag has no states of. A leader observer whose gain makes
no difference in the run (a leader at constant v and omega: every estimate exact, whatever the
gain) cannot be told from another.

**Beside external robots** (``cmas run --external-robots``) an agent read its robot's own
odometry, in the robot's odometry frame and stamped by its clock; the check reads it as the agent
did (:mod:`cmas_tools.analysis.agent_frames`: ``odom_origin`` and the mission's start from the
run's record). The zero commands after an agent's last decision (its own at the mission's end,
``cmas run``'s last one) answer no odometry and publish no state: they are counted (a note), not
recomputed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_leader.controllers import make_controller
from cmas_leader.trajectories import reference_from_parameters
from cmas_tools.analysis.agent_frames import AgentFrame, agent_frame, decision_instants, team_topics
from cmas_tools.analysis.replay_record import (
    RobotCheck,
    TeamRecord,
    matched_commands,
    read_commands,
    read_states,
    read_team,
)
from cmas_tools.analysis.replay_team import LeaderLaw, check_agent, full_parameters, replica
from cmas_tools.analysis.run_metrics import run_parameters, run_scenario
from cmas_tools.analysis.run_status import read_run_record
from cmas_tools.bag.reader import Bag, BagError, require_topics

__all__ = ["DEFAULT_TOLERANCE", "CheckReport", "RobotCheck", "check_controllers"]

DEFAULT_TOLERANCE = 1e-9


@dataclass
class CheckReport:
    bag: str
    tolerance: float
    gains: str | None
    controller: str
    robots: list[RobotCheck]

    @property
    def passed(self) -> bool:
        """Every robot checked reproduced (those not checked are named, never counted as a pass)."""
        return all(r.passed(self.tolerance) for r in self.robots if not r.not_checked)

    def as_dict(self) -> dict:
        return {
            "bag": self.bag,
            "tolerance": self.tolerance,
            "gains": self.gains,
            "controller": self.controller,
            "passed": self.passed,
            "robots": [r.as_dict() for r in self.robots],
        }

    def render(self) -> str:
        lines = [
            f"replay check: {self.bag}: leader controller {self.controller}"
            + (f", gains {self.gains}" if self.gains else "")
            + f"; tolerance {self.tolerance:g}",
            f"  {'robot':<12} {'commands':>8} {'max|dv| m/s':>12} {'RMS dv':>10} {'max|dω| rad/s':>14} "
            f"{'RMS dω':>10}  result",
        ]
        for r in self.robots:
            if r.not_checked:
                lines.append(
                    f"  {r.robot:<12} {'-':>8} {'':>12} {'':>10} {'':>14} {'':>10}  not checked: {r.not_checked}"
                )
                continue
            verdict = (
                "same"
                if r.passed(self.tolerance)
                else (
                    f"DIFFERS from t={r.first_difference:.2f} s"
                    if r.first_difference is not None
                    else "nothing compared"
                )
            )
            extra = []
            if r.resolved_earlier:
                extra.append(f"{r.resolved_earlier} decisions used an earlier message than the newest sent")
            if r.skipped:
                extra.append(f"{r.skipped} watchdog commands skipped")
            if r.unexplained:
                extra.append(f"{r.unexplained} commands without odometry at their instant")
            if r.max_dstate > self.tolerance:
                extra.append(
                    f"its published state (consensus speed, leader estimate) differs by up to {r.max_dstate:.3g}"
                )
            extra += r.notes
            lines.append(
                f"  {r.robot:<12} {r.compared:>8} {r.max_dv:>12.3g} {r.rms_dv:>10.3g} {r.max_domega:>14.3g} "
                f"{r.rms_domega:>10.3g}  {verdict}" + (f" ({'; '.join(extra)})" if extra else "")
            )
        skipped = [r.robot for r in self.robots if r.not_checked]
        verdict = "PASS: every command checked reproduced" if self.passed else "FAIL: commands differ"
        lines.append(f"replay check: {verdict}" + (f" ({len(skipped)} robots not checked)" if skipped else ""))
        return "\n".join(lines)


# -- inputs from the bag ----------------------------------------------------------------------
def _node_params(params: dict, robot: str) -> dict:
    for name in (f"/{robot}/controller", f"{robot}/controller"):
        if name in params:
            return params[name]
    raise BagError(f"run/params.yaml has no parameters for /{robot}/controller (it has: {', '.join(params)})")


def _beyond_the_check(p: dict, robot: str, bag: Bag, agents: list[str]) -> str:
    """Why an agent's commands cannot be recomputed here ("" if they can); ``p``: its parameters
    completed (:func:`cmas_tools.analysis.replay_team.full_parameters`), ``agents``: the run's."""
    if p["safety.min_distance"] > 0:
        if p["safety.scan_topic"]:
            return f"the safety filter on a range scan ({p['safety.scan_topic']}), which the bag does not hold"
        avoided = [r for r in p["safety.state_sources"] or [] if r and r != robot]
        unknown = [r for r in avoided if r not in agents]
        if unknown:
            return f"the safety filter on the states of {', '.join(unknown)}, which the bag does not hold"
        if not avoided and _surroundings_topic(robot) not in bag.topics:
            return f"the safety filter, whose reports ({_surroundings_topic(robot)}) the bag does not hold"
    return ""


def _surroundings_topic(robot: str) -> str:
    return f"/{robot}/surroundings"


def _limits(p: dict):

    return ActuatorLimits.from_parameters(p.get("v_max", 0.0), p.get("omega_max", 0.0))


# -- the leader -------------------------------------------------------------------------------
def reference_parameters(p: dict) -> dict:
    """The leader's ``reference.*`` parameters, nested or dotted as a params file holds them."""
    reference = dict(p.get("reference") or {})
    if not reference:
        reference = {k[len("reference.") :]: v for k, v in p.items() if k.startswith("reference.")}
    if not reference:
        raise BagError("run/params.yaml: the leader has no reference.* parameters")
    return reference


def leader_controller(p: dict, gains: Path | None):
    kind = p.get("controller", "convex")
    kanayama = dict(p.get("kanayama") or {k[len("kanayama.") :]: v for k, v in p.items() if k.startswith("kanayama.")})
    try:
        controller, _ = make_controller(
            kind, str(gains) if gains else None, bool(p.get("allow_uncertified", False)), kanayama
        )
    except ValueError as exc:
        raise BagError(f"cannot rebuild the leader's controller: {exc}") from None
    return controller


def check_leader(
    record: TeamRecord, robot: str, p: dict, controller, tolerance: float, frame: AgentFrame
) -> RobotCheck:
    result = RobotCheck(robot)
    trajectory = reference_from_parameters(reference_parameters(p))
    limits = _limits(p)
    decisions = {}
    for odom, pose in decision_instants(record.odometry[robot], frame):
        if pose is None:
            decisions[round(odom.t, 9)] = (0.0, 0.0)
            continue
        out = controller.command(np.array(pose), trajectory.sample(odom.t))
        v, omega = limits.saturate(out.v, out.omega)
        decisions[round(odom.t, 9)] = (float(v), float(omega))
    result.decisions = len(decisions)
    for _, sent, decided in matched_commands(read_commands(record, robot, result), decisions, result, tolerance):
        result.add(sent.t, decided[0] - sent.v, decided[1] - sent.omega, tolerance)
    return result


# -- the whole check --------------------------------------------------------------------------
def check_controllers(
    bag: Bag, gains: Path | None = None, tolerance: float = DEFAULT_TOLERANCE, leader_override=None
) -> CheckReport:
    """Recompute every agent's commands from the bag; ``gains`` replaces the recorded gain file,
    ``leader_override`` (a controller object) the leader's controller altogether."""

    params = run_parameters(bag)
    if params is None:
        raise BagError(
            f"bag {bag.folder or bag.path}: no run/params.yaml beside the bag: the check needs the nodes' "
            "parameters, which `cmas run` keeps in <bag folder>/run/"
        )
    scenario = run_scenario(bag)
    if scenario is None:
        raise BagError(
            f"bag {bag.folder or bag.path}: no run/scenario.yaml beside the bag: the check needs the run's team, "
            "which `cmas run` keeps in <bag folder>/run/"
        )
    agents = [name.strip("/").split("/")[0] for name in params if name.endswith("/controller")]
    leader, followers = scenario.leader.id, [f.id for f in scenario.followers]
    absent = [robot for robot in [leader, *followers] if robot not in agents]
    if absent:
        raise BagError(
            f"run/params.yaml: no parameters of {', '.join(absent)} (agents: {agents}), whom run/scenario.yaml names"
        )
    run = read_run_record(bag.folder)
    frames = {robot: agent_frame(_node_params(params, robot), robot, run) for robot in agents}
    require_topics(bag, list(team_topics(frames)))
    lp = _node_params(params, leader)
    recorded_gains = bag.folder / "run" / "gains.json" if bag.folder is not None else None
    if lp.get("controller", "convex") == "convex":
        use_gains = Path(gains) if gains else recorded_gains
        if use_gains is None or not use_gains.is_file():
            raise BagError(
                f"bag {bag.folder or bag.path}: the leader ran the convex controller but its gain file "
                f"{use_gains} is missing (pass --gains FILE)"
            )
    else:
        use_gains = None
        if gains:
            raise BagError(f"--gains: the leader ran the {lp.get('controller')} controller, which takes no gain file")
    controller = leader_override or leader_controller(lp, use_gains)
    robots = _check_team(bag, params, frames, leader, followers, controller, tolerance)
    return CheckReport(
        str(bag.folder or bag.path),
        tolerance,
        str(use_gains) if use_gains else None,
        getattr(controller, "name", lp.get("controller", "?")),
        robots,
    )


def _check_team(
    bag: Bag, params: dict, frames: dict[str, AgentFrame], leader: str, followers: list[str], controller, tolerance
) -> list[RobotCheck]:
    """Every agent's check, the leader first: one it cannot recompute named, with why."""
    full = {robot: full_parameters(_node_params(params, robot), robot != leader) for robot in [leader, *followers]}
    beyond = {robot: _beyond_the_check(p, robot, bag, list(frames)) for robot, p in full.items()}
    if all(beyond.values()):
        raise BagError(
            f"bag {bag.folder or bag.path}: nothing to check: no agent's commands can be recomputed "
            f"(the leader: {beyond[leader]})"
        )
    filtered = {
        r: _surroundings_topic(r)
        for r, p in full.items()
        if not beyond[r] and p["safety.min_distance"] > 0 and _surroundings_topic(r) in bag.topics
    }
    record = read_team(bag, frames, filtered)
    states = {a: read_states(record, a) for a in frames}
    lp = _node_params(params, leader)
    if beyond[leader]:
        robots = [RobotCheck(leader, not_checked=beyond[leader])]
    elif full[leader]["safety.min_distance"] == 0:  # its odometry alone: the leader's own check, exact
        robots = [check_leader(record, leader, lp, controller, tolerance, frames[leader])]
    else:
        law = LeaderLaw(controller, reference_from_parameters(reference_parameters(lp)))
        agent = replica(full[leader], leader, law)
        lockstep = bool(full[leader]["lockstep_source"])
        robots = [check_agent(record, leader, agent, [], states, frames[leader], tolerance, lockstep)]
    for follower in sorted(followers):
        p = full[follower]
        if beyond[follower]:
            robots.append(RobotCheck(follower, not_checked=beyond[follower]))
            continue
        agent = replica(p, follower)
        sources = agent.sources
        missing = [s for s in sources if s not in states]
        if missing:
            raise BagError(
                f"bag {bag.folder or bag.path}: {follower} hears {', '.join(missing)}, whose state topic is not in the bag"
            )
        lockstep = bool(p["lockstep_source"])
        robots.append(check_agent(record, follower, agent, sources, states, frames[follower], tolerance, lockstep))
    return robots
