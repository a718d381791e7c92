"""Replay regression: fresh controllers fed a bag's odometry, compared with its recorded cmd_vel.

No DDS: the bag's odometry and time drive, in process, the same code the agents run — the
controller cores (:func:`cmas_leader.controllers.make_controller`,
:class:`cmas_follower.consensus.FollowerConsensus`), built from the parameters the nodes had
(``run/params.yaml`` in the bag folder) and the leader's gain file (``run/gains.json``, or
another one to check a changed controller), wrapped in the same decision rules as
:class:`cmas_common.agent_node.AgentNode` (one decision per control period, heading unwrapping,
refusal of non-finite odometry, actuator saturation) and the follower node (stop while a
neighbour is unheard or stale).

The leader's decision depends on its odometry only, so an unchanged leader reproduces its
recorded commands bit for bit. A follower's also depends on which neighbour states it had
received when its odometry arrived, which DDS delivery order decides and the bag does not hold
exactly. A state the follower used was sent before the follower sent its command, and a
follower only moves forward in each neighbour's sequence; so for each decision the check takes,
per neighbour, the newest state sent before the command or one of the two before it, or else the
one the previous decision used (nothing new delivered since), newest first, and keeps the first combination that
reproduces the recorded command and the speed state v_i the next driving decision publishes (its
``consensus_speed``, which actuator saturation does not clip: under saturation several inputs
give the same command, and only v_i carries the choice forward). An unchanged
follower is reproduced exactly; a changed one matches no candidate, and the check reports its
difference against the newest candidates. ``resolved_earlier`` counts the decisions that used an
earlier message than the newest one sent.

**Beside external robots** (``cmas run --external-robots``) an agent read its robot's own
odometry, in the robot's odometry frame and stamped by its clock; the check reads it as the agent
did (:mod:`cmas_tools.analysis.agent_frames`: ``odom_origin`` and the mission's start from the
run's record). The zero commands after an agent's last decision (its own at the mission's end,
``cmas run``'s last one) answer no odometry and publish no state: they are counted (a note), not
recomputed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_common.angles import HeadingUnwrapper
from cmas_common.command_types import command_velocity
from cmas_common.parameters import flat_names
from cmas_follower.consensus import FollowerConsensus, follower_decision
from cmas_leader.controllers import make_controller
from cmas_leader.trajectories import reference_from_parameters
from cmas_tools.analysis.agent_frames import AgentFrame, Odom, agent_frame, decision_instants, team_topics
from cmas_tools.analysis.run_metrics import WATCHDOG_STATUS, run_parameters, run_scenario
from cmas_tools.analysis.run_status import read_run_record
from cmas_tools.bag.reader import Bag, BagError, read_messages, require_topics

DEFAULT_TOLERANCE = 1e-9
_CANDIDATES = 3  # the newest state sent before a command, and the two before it


@dataclass
class RobotCheck:
    """The comparison of one robot's recomputed commands with the recorded ones."""

    robot: str
    decisions: int = 0
    compared: int = 0
    max_dv: float = 0.0
    max_domega: float = 0.0
    sum_dv2: float = 0.0
    sum_domega2: float = 0.0
    first_difference: float | None = None  # simulated time of the first command beyond tolerance
    resolved_earlier: int = 0
    skipped: int = 0  # the odometry watchdog's stops: they answer no odometry, so nothing to recompute
    unexplained: int = 0  # recorded commands with no odometry of their instant in the bag (counted as differing)
    notes: list[str] = field(default_factory=list)
    not_checked: str = ""  # why this robot's commands are not recomputed (its law is not one the check replays)

    def add(self, t: float, dv: float, domega: float, tolerance: float) -> None:
        self.compared += 1
        dv, domega = abs(dv), abs(domega)
        if not (math.isfinite(dv) and math.isfinite(domega)):
            dv = domega = math.inf
        self.max_dv, self.max_domega = max(self.max_dv, dv), max(self.max_domega, domega)
        self.sum_dv2 += dv * dv
        self.sum_domega2 += domega * domega
        if self.first_difference is None and max(dv, domega) > tolerance:
            self.first_difference = t

    @property
    def rms_dv(self) -> float:
        return math.sqrt(self.sum_dv2 / self.compared) if self.compared else 0.0

    @property
    def rms_domega(self) -> float:
        return math.sqrt(self.sum_domega2 / self.compared) if self.compared else 0.0

    def passed(self, tolerance: float) -> bool:
        return self.compared > 0 and max(self.max_dv, self.max_domega) <= tolerance

    def as_dict(self) -> dict:
        return {
            "robot": self.robot,
            "decisions": self.decisions,
            "compared": self.compared,
            "max_abs_dv": self.max_dv,
            "rms_dv": self.rms_dv,
            "max_abs_domega": self.max_domega,
            "rms_domega": self.rms_domega,
            "first_difference_t": self.first_difference,
            "resolved_earlier": self.resolved_earlier,
            "skipped": self.skipped,
            "unexplained": self.unexplained,
            "notes": list(self.notes),
            "not_checked": self.not_checked or None,
        }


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
                extra.append(f"{r.resolved_earlier} inputs were an earlier neighbour message")
            if r.skipped:
                extra.append(f"{r.skipped} watchdog commands skipped")
            if r.unexplained:
                extra.append(f"{r.unexplained} commands without odometry at their instant")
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
@dataclass(frozen=True)
class _Sent:
    """A recorded command with the agent state published right after it."""

    sent_ns: int  # the cmd_vel's send time
    v: float
    omega: float
    t: float  # the state's stamp: the decision's instant
    status: str
    consensus_heading: float
    consensus_speed: float


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@dataclass
class _TeamRecord:
    """What the check reads of every agent's odometry, commands and states, from one pass over
    the bag (a pass a topic was one over every chunk, each holding every topic: O(N^2))."""

    where: str
    odometry: dict[str, list[Odom]]
    commands: dict[str, list[tuple[int, float, float]]]  # send time [ns], v, omega
    states: dict[
        str, list[tuple[int, float, str, float, float]]
    ]  # send time [ns], stamp, status, consensus heading, speed


def _read_team(bag: Bag, frames: dict[str, AgentFrame]) -> _TeamRecord:
    agents = list(frames)
    record = _TeamRecord(
        str(bag.folder or bag.path), {a: [] for a in agents}, {a: [] for a in agents}, {a: [] for a in agents}
    )
    topics = team_topics(frames)
    for m in read_messages(bag, topics):
        robot, kind = topics[m.topic]
        if kind == "odom":
            record.odometry[robot].append(frames[robot].odometry(m.message))
        elif kind == "cmd_vel":
            record.commands[robot].append((m.publish_time_ns, *command_velocity(m.message)))  # Twist or TwistStamped
        else:
            s = m.message
            record.states[robot].append(
                (m.publish_time_ns, _stamp(s), s.status, s.consensus_heading, s.consensus_speed)
            )
    return record


def _read_commands(record: _TeamRecord, robot: str, result: RobotCheck) -> list[_Sent]:
    """The robot's cmd_vel in send order, each paired with the state it published after it; zero
    commands after the last state (the mission's end: they answer no odometry) are noted in
    ``result``, not paired."""
    cmds = sorted(record.commands[robot], key=lambda c: c[0])
    states = sorted(record.states[robot], key=lambda s: s[0])
    ending = cmds[len(states) :]
    if ending and states and ending[0][0] > states[-1][0] and all(c[1:] == (0.0, 0.0) for c in ending):
        cmds = cmds[: len(states)]
        zeros = f"{len(ending)} zero command" + ("s" if len(ending) != 1 else "")
        result.notes.append(f"{zeros} after the last decision (the mission's end) not recomputed")
    if len(cmds) != len(states):
        raise BagError(
            f"bag {record.where}: /{robot}/cmd_vel has {len(cmds)} messages but /{robot}/state "
            f"{len(states)}: every decision publishes one of each"
        )
    return [_Sent(c[0], c[1], c[2], *s[1:]) for c, s in zip(cmds, states)]


def _read_states(record: _TeamRecord, robot: str) -> tuple[np.ndarray, list[tuple[float, float, float]]]:
    """(send times (n,), [(stamp, consensus heading, consensus speed)]) of ``/<robot>/state``."""
    rows = sorted(record.states[robot], key=lambda r: r[0])
    return np.array([r[0] for r in rows], dtype=np.int64), [(r[1], r[3], r[4]) for r in rows]


def _node_params(params: dict, robot: str) -> dict:
    for name in (f"/{robot}/controller", f"{robot}/controller"):
        if name in params:
            return params[name]
    raise BagError(f"run/params.yaml has no parameters for /{robot}/controller (it has: {', '.join(params)})")


def _beyond_the_check(p: dict) -> str:
    """Why an agent's commands cannot be recomputed here ("" if they can): the safety filter acts
    on what the robot sensed, the formation protocol and the observer on estimates, neither of
    which this check replays."""
    if float(flat_names(p).get("safety.min_distance", 0.0) or 0.0) > 0:
        return "the safety filter"
    if p.get("protocol", "paper") != "paper":
        return f"protocol {p['protocol']}"
    if p.get("observer"):
        return "the leader observer"
    return ""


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
    record: _TeamRecord, robot: str, p: dict, controller, tolerance: float, frame: AgentFrame
) -> RobotCheck:
    result = RobotCheck(robot)
    trajectory = reference_from_parameters(reference_parameters(p))
    limits = _limits(p)
    unwrap = HeadingUnwrapper()
    decisions = {}
    for odom in decision_instants(record.odometry[robot], frame):
        if not odom.finite:
            decisions[round(odom.t, 9)] = (0.0, 0.0)
            continue
        pose = (odom.x, odom.y, unwrap(odom.yaw))
        out = controller.command(np.array(pose), trajectory.sample(odom.t))
        v, omega = limits.saturate(out.v, out.omega)
        decisions[round(odom.t, 9)] = (float(v), float(omega))
    result.decisions = len(decisions)
    for _, sent, decided in _matched_commands(_read_commands(record, robot, result), decisions, result, tolerance):
        result.add(sent.t, decided[0] - sent.v, decided[1] - sent.omega, tolerance)
    return result


def _matched_commands(sent_list: list[_Sent], by_stamp: dict, result: RobotCheck, tolerance: float):
    """Each recorded command to explain, as (its index, it, the entry of ``by_stamp`` at its stamp).
    Watchdog stops are counted as skipped; a command with no entry as unexplained (an infinite
    difference): neither is yielded."""
    for k, sent in enumerate(sent_list):
        if sent.status == WATCHDOG_STATUS:
            result.skipped += 1
            continue
        found = by_stamp.get(round(sent.t, 9))
        if found is None:
            result.unexplained += 1
            result.add(sent.t, math.inf, math.inf, tolerance)
            continue
        yield k, sent, found


# -- a follower -------------------------------------------------------------------------------
def check_follower(
    record: _TeamRecord, robot: str, p: dict, tolerance: float, neighbour_states: dict, frame: AgentFrame
) -> RobotCheck:
    """``neighbour_states``: {source: (send times, [(stamp, heading, speed)])} of every agent."""

    result = RobotCheck(robot)
    leader_id = p.get("leader_id", "leader")
    leader_weight = float(p.get("leader_weight", 0.0))
    names = [n for n in p.get("neighbours", [""]) if n]
    weights = [float(w) for w in p.get("neighbour_weights", [0.0])][: len(names)]
    timeout = float(p.get("neighbour_timeout", 0.5))
    rate = float(p.get("control_rate", 50.0))
    limits = _limits(p)
    consensus = FollowerConsensus(dict(zip(names, weights)), leader_weight, float(p.get("initial_speed", 0.0)))
    sources = names + ([leader_id] if leader_weight > 0 else [])
    missing = [s for s in sources if s not in neighbour_states]
    if missing:
        raise BagError(f"bag {record.where}: {robot} hears {', '.join(missing)}, whose state topic is not in the bag")
    unwrap = HeadingUnwrapper()
    odometry = {round(o.t, 9): o for o in decision_instants(record.odometry[robot], frame)}
    result.decisions = len(odometry)
    used = {s: 0 for s in sources}  # per source: 1 + index of the newest message used so far (0: none yet)
    sent_list = _read_commands(record, robot, result)

    def decide(t, pose, chosen, speed_state):
        """The node's decision (``follower_decision``) with the heard states ``chosen``
        {source: index or None}, from the speed state ``speed_state``."""
        consensus._speed = speed_state
        heard = {s: neighbour_states[s][1][i] for s, i in chosen.items() if i is not None}
        v, omega, status = follower_decision(consensus, heard, leader_id, t, pose[2], timeout, 1.0 / rate)
        if status != "ok":
            return 0.0, 0.0, status, speed_state
        v, omega = limits.saturate(v, omega)
        return float(v), float(omega), "ok", consensus.speed

    speed_state = consensus.speed
    for k, sent, odom in _matched_commands(sent_list, odometry, result, tolerance):
        if not odom.finite:
            result.add(sent.t, -sent.v, -sent.omega, tolerance)
            continue
        pose = (odom.x, odom.y, unwrap(odom.yaw))
        options = {}
        for s in sources:
            send_times = neighbour_states[s][0]
            # c messages heard (c = 0: none yet, else the newest is index c - 1): at most the number
            # sent before the command, at least as many as the previous decision had
            # sent before the command, and as a last resort what the previous decision had (nothing
            # new delivered yet: a subscription still matching at start-up misses several)
            newest = int(np.searchsorted(send_times, sent.sent_ns, side="left"))
            lowest = min(newest, max(used[s], newest - _CANDIDATES + 1))
            counts = list(range(newest, lowest - 1, -1)) + ([used[s]] if used[s] < lowest else [])
            options[s] = [c - 1 if c > 0 else None for c in counts]
        # v_i(t_k+1), the speed state this step makes: the next driving decision publishes it as
        # its consensus speed, unsaturated (the command may be clipped; stops publish 0)
        next_speed = next((n.consensus_speed for n in sent_list[k + 1 :] if n.status == "ok"), None)
        best = None
        for combo in itertools.product(*(options[s] for s in sources)):
            chosen = dict(zip(sources, combo))
            v, omega, status, new_speed = decide(sent.t, pose, chosen, speed_state)
            if best is None:
                best = (chosen, v, omega, status, new_speed)
            same_now = abs(v - sent.v) <= tolerance and abs(omega - sent.omega) <= tolerance
            same_status = (status == "ok") == (sent.status == "ok")
            same_next = next_speed is None or status != "ok" or abs(new_speed - next_speed) <= tolerance
            if same_now and same_status and same_next:
                best = (chosen, v, omega, status, new_speed)
                break
        assert best is not None  # itertools.product of non-empty option lists yields at least once
        chosen, v, omega, status, speed_state = best
        newest_combo = {s: options[s][0] for s in sources}
        if chosen != newest_combo:
            result.resolved_earlier += 1
        for s, i in chosen.items():
            if i is not None:
                used[s] = max(used[s], i + 1)
        result.add(sent.t, v - sent.v, omega - sent.omega, tolerance)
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
    beyond = {robot: _beyond_the_check(_node_params(params, robot)) for robot in [leader, *followers]}
    if all(beyond.values()):
        raise BagError(
            f"bag {bag.folder or bag.path}: nothing to check: every agent ran {beyond[leader]} "
            "(the check replays the leader's law and Section 5's protocol, without the safety filter)"
        )
    record = _read_team(bag, frames)
    robots = [
        RobotCheck(leader, not_checked=beyond[leader])
        if beyond[leader]
        else check_leader(record, leader, lp, controller, tolerance, frames[leader])
    ]
    states = {a: _read_states(record, a) for a in agents}
    for follower in sorted(followers):
        if beyond[follower]:
            robots.append(RobotCheck(follower, not_checked=beyond[follower]))
        else:
            p = _node_params(params, follower)
            robots.append(check_follower(record, follower, p, tolerance, states, frames[follower]))
    return CheckReport(
        str(bag.folder or bag.path),
        tolerance,
        str(use_gains) if use_gains else None,
        getattr(controller, "name", lp.get("controller", "?")),
        robots,
    )
