"""The processes of a run: their layout, starting them, their faults, stopping them.

``cmas run`` (and ``cmas replay``) start each node as ``python -m <module> --ros-args ...`` in a
session of its own; the wait for their discovery, the start and their supervision are
:mod:`cmas_tools.launch.supervision`. Stopping is SIGINT, a grace, then SIGKILL.

Which node runs in which process is the run's *layout* (:func:`plan_processes`): a process per
node (``per-robot``), every node in one (``one-process``), or the agents in K processes
(``grouped``); the nodes, their names, namespaces, topics and parameters are the same in each.
"""

from __future__ import annotations

import contextlib
import ctypes
import enum
import functools
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy

from cmas_common.publishers import ACK_WAIT_S
from cmas_common.runner import TEARDOWN_S, TEARDOWN_TIMED_OUT
from cmas_tools.scenario import Scenario

if TYPE_CHECKING:
    from cmas_tools.launch.supervision import PublisherWatch

#: prctl(2) option: the signal a process gets when its parent dies
PR_SET_PDEATHSIG = 1


class Ending(enum.Enum):
    """How a mission ended, as the runner saw it."""

    COMPLETE = "complete"  #: the simulator (or the wall clock, beside external robots) reached the end
    DIED = "died"  #: a process of the run died; the message is its death notice
    CONTAMINATED = "contaminated"  #: a publisher that is not the run's own; the message names it
    FAILED = "failed"  #: the run could not go on (it could not start, the robots went silent)
    INTERRUPTED = "interrupted"  #: a signal stopped it before its end
    STOPPED = "stopped"  #: the team-wide stop (/cmas/stop) stopped it before its end; the message says so


@dataclass(frozen=True)
class Outcome:
    """What :func:`supervise` (or :func:`cmas_tools.launch.external.supervise_external`) returns:
    how the mission ended and, unless complete or interrupted, the one message that says why;
    ``process``: the name of the process whose death it reports (said once, not again at the stop)."""

    ending: Ending
    message: str = ""
    process: str = ""

    @property
    def status(self) -> str:
        """The run's status this outcome gives (:mod:`cmas_tools.analysis.run_status`): a death
        is a failure."""
        return Ending.FAILED.value if self.ending is Ending.DIED else self.ending.value

    @property
    def complete(self) -> bool:
        return self.ending is Ending.COMPLETE


COMPLETE = Outcome(Ending.COMPLETE)
INTERRUPTED = Outcome(Ending.INTERRUPTED)


class RunError(RuntimeError):
    """A run that cannot start or did not finish; the message says why."""


#: The layouts of a run (``cmas run --layout``).
LAYOUTS = ("per-robot", "one-process", "grouped")

RECORDER = "/recorder"
SIMULATOR = "/simulator"


@dataclass(frozen=True)
class ProcessPlan:
    """One process of a run: its name (its log is ``logs/<name>.log``), what it runs and the
    fully qualified names of the nodes it holds."""

    name: str
    module: str
    namespace: str | None  # None: the nodes choose (team_process)
    args: tuple[str, ...]
    nodes: tuple[str, ...]

    @property
    def holds_recorder(self) -> bool:
        return RECORDER in self.nodes

    @property
    def on_orphan(self) -> int:
        """What the kernel sends it if ``cmas run`` dies: SIGINT to a process holding the recorder
        (it closes the bag), SIGKILL to any other (see :func:`spawn`)."""
        return signal.SIGINT if self.holds_recorder else signal.SIGKILL


def stop_grace(nodes: tuple[str, ...]) -> float:
    """How long a process holding ``nodes`` gets to stop before it is killed: each of its nodes'
    acknowledgement wait in turn (at least one), the recorder's drain (up to 30 s) if it holds
    it, and the bounded teardown (cmas_common.runner), with a margin for a loaded machine: 15 s
    for a lone simulator, agent or viz node, 45 s for a lone recorder."""
    senders = sum(1 for node in nodes if node != RECORDER)
    return ACK_WAIT_S * max(1, senders) + (30.0 if RECORDER in nodes else 0.0) + TEARDOWN_S + 5.0


def team_plan(name: str, nodes: list[str], leader: str | None, followers: list[str]) -> ProcessPlan:
    """A :mod:`cmas_tools.launch.team_process` holding ``nodes`` (in the order given; also a host's
    nodes in a multi-host run, :mod:`cmas_tools.launch.hosts`)."""
    args = [] if RECORDER in nodes else ["--no-recorder"]
    args += [] if SIMULATOR in nodes else ["--no-simulator"]
    args += ["--leader", leader] if leader is not None else []
    args += ["--followers", *followers] if followers else []
    return ProcessPlan(name, "cmas_tools.launch.team_process", None, tuple(args), tuple(nodes))


def agent_blocks(agents: list[str], processes: int) -> list[list[str]]:
    """``agents`` in ``processes`` contiguous blocks, in order, sizes differing by at most one
    (the last ones larger: the first holds the simulator and the recorder too).

    Blocks, not round-robin: a state heard inside its own process is a cheaper delivery (170-340
    us to the receiving process across processes, benchmarks/bench_delivery.py; about 75 us in one
    process, derived from a 31-robot lockstep run), and the generated graphs link a follower
    mostly to nearby indices. Edges across the two processes of K = 2 for
    50 generated followers (``cmas scenario generate --seed 3``), blocks against round-robin:
    chain 1 / 50, ring-with-leader 2 / 51, k-nearest 24 / 62, random-tree 19 / 20, tree 26 / 25,
    star 26 / 25 (the leader's block hears it at home either way)."""
    if not 1 <= processes <= len(agents):
        raise ValueError(f"expected 1 to {len(agents)} processes for {len(agents)} agents, got {processes}")
    size, extra = divmod(len(agents), processes)
    blocks, start = [], 0
    for k in range(processes):
        end = start + size + (1 if k >= processes - extra else 0)
        blocks.append(agents[start:end])
        start = end
    return blocks


#: Where ``grouped`` can put the simulator and the recorder (:func:`plan_processes`).
PLACEMENTS = ("with-agents", "apart", "together")
#: The default: with the first block of agents, so the run has K processes. Measured at
#: ``--processes 2 --speed 0`` on this 2-core machine (median of 3 to 5 runs, real_time_factor of
#: stats/simulator.json): the paper team 5.5x with-agents, 4.4x apart, 4.4x together; a
#: generated 25-follower random tree 2.3x, 1.6x, 1.6x. The simulator's odometry to the recorder
#: and to the first block, and that block's answers, then stay inside one process.
#: ``CMAS_GROUPED_PLACEMENT`` (read by ``cmas run``) chooses another, to measure it again.
GROUPED_PLACEMENT = "with-agents"


def plan_processes(scenario: Scenario, layout: str, processes: int | None = None, placement: str | None = None):
    """The processes of a run (the viz node apart) in start order, as :class:`ProcessPlan`.

    - ``per-robot``: the recorder, the simulator, the leader and each follower in a process of
      its own (``python -m`` of each node's module);
    - ``one-process``: every node in one process, ``team``;
    - ``grouped``: the agents (the leader first, then the followers in the scenario's order) in
      ``processes`` contiguous blocks (:func:`agent_blocks`), ``agents-1`` .. ``agents-K``; the
      simulator and the recorder by ``placement`` (default :data:`GROUPED_PLACEMENT`):
      ``with-agents`` in ``agents-1`` (K processes), ``apart`` each alone (``simulator``,
      ``recorder``: K + 2), ``together`` in one process ``simulator-recorder`` (K + 1).
    """
    leader = scenario.leader.id
    followers = [f.id for f in scenario.followers]
    controller = {robot: f"/{robot}/controller" for robot in scenario.robot_ids}
    if layout == "per-robot":
        return [
            ProcessPlan("recorder", "cmas_tools.bag.recorder_node", "/", (), (RECORDER,)),
            ProcessPlan("simulator", "cmas_sim.sim_node", "/", (), (SIMULATOR,)),
            ProcessPlan(leader, "cmas_leader.leader_node", f"/{leader}", (), (controller[leader],)),
            *(ProcessPlan(f, "cmas_follower.follower_node", f"/{f}", (), (controller[f],)) for f in followers),
        ]
    if layout == "one-process":
        return [team_plan("team", [RECORDER, SIMULATOR, *controller.values()], leader, followers)]
    if layout != "grouped":
        raise ValueError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")
    placement = placement or GROUPED_PLACEMENT
    if placement not in PLACEMENTS:
        raise ValueError(f"placement: expected one of {', '.join(PLACEMENTS)}, got {placement!r}")
    blocks = agent_blocks(scenario.robot_ids, processes or 1)
    plans = []
    if placement == "apart":
        plans += [
            ProcessPlan("recorder", "cmas_tools.bag.recorder_node", "/", (), (RECORDER,)),
            ProcessPlan("simulator", "cmas_sim.sim_node", "/", (), (SIMULATOR,)),
        ]
    elif placement == "together":
        plans.append(team_plan("simulator-recorder", [RECORDER, SIMULATOR], None, []))
    for k, block in enumerate(blocks):
        infrastructure = [RECORDER, SIMULATOR] if placement == "with-agents" and k == 0 else []
        has_leader = block[0] == leader
        plans.append(
            team_plan(
                f"agents-{k + 1}",
                [*infrastructure, *(controller[robot] for robot in block)],
                leader if has_leader else None,
                block[1:] if has_leader else block,
            )
        )
    return plans


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    log: Path
    nodes: tuple[str, ...] = ()  # the fully qualified names of the nodes it holds
    plan: ProcessPlan | None = None  # what started it (spawn_plan): what a respawn starts again
    replaced: bool = False  # dead, and restarted as another Child (cmas run --respawn)

    def stop_grace(self) -> float:
        return stop_grace(self.nodes)

    def held(self) -> str:
        """``" (holding /a, /b, ...)"`` for a process of several nodes, else nothing."""
        return f" (holding {', '.join(self.nodes)})" if len(self.nodes) > 1 else ""

    def tail(self, lines: int = 12) -> str:
        try:
            text = self.log.read_text(errors="replace").rstrip().splitlines()
        except OSError:
            return "(no log)"
        return "\n".join("    | " + line for line in text[-lines:])


# -- the processes ----------------------------------------------------------------------------
_prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up here: the child only calls it


def _die_with_parent(signum: int) -> None:
    """In the child, before it runs: ``signum`` when the process that started it dies (Linux
    PR_SET_PDEATHSIG), so no node of a run outlives ``cmas run``, even SIGKILLed."""
    _prctl(PR_SET_PDEATHSIG, signum, 0, 0, 0)


def spawn(
    name: str,
    module: str,
    namespace: str | None,
    params_file: Path,
    logs: Path,
    env: dict,
    args: tuple[str, ...] = (),
    on_orphan: int = signal.SIGKILL,
    log_name: str | None = None,
    ros_args: tuple[str, ...] = (),
) -> Child:
    """Start ``python -m module [args] --ros-args ...`` in ``namespace`` (None: the nodes choose),
    in a session of its own (a terminal's Ctrl-C reaches ``cmas run`` only, which stops the nodes
    in order), and sent ``on_orphan`` if ``cmas run`` dies. SIGKILL by default: with nobody left
    to kill a node whose stop hangs (rclpy 7.1.6 was seen blocked, deaf to SIGINT, when all its
    peers stopped at once), a node must not outlive its run; a recorder gets SIGINT instead, to
    close its bag."""
    log = logs / f"{log_name or name}.log"
    remap = ["-r", f"__ns:={namespace}"] if namespace is not None else []
    cmd = [sys.executable, "-m", module, *args, "--ros-args", *remap, "--params-file", str(params_file), *ros_args]
    handle = open(log, "w")
    process = subprocess.Popen(
        cmd,
        stdout=handle,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
        preexec_fn=functools.partial(_die_with_parent, on_orphan),
    )
    handle.close()
    return Child(name, process, log)


def spawn_plan(plan: ProcessPlan, params_file: Path, logs: Path, env: dict) -> Child:
    """Start the process ``plan`` describes (:func:`spawn`, sent :attr:`ProcessPlan.on_orphan` if
    ``cmas run`` dies); the child knows the nodes it holds."""
    child = spawn(plan.name, plan.module, plan.namespace, params_file, logs, env, plan.args, plan.on_orphan)
    child.nodes = plan.nodes
    child.plan = plan
    return child


class Faults:
    """The faults of a run, as :func:`supervise` applies them: the scenario's scheduled kills
    (``kills``: (robot, simulated s), each SIGKILLed once the clock ``progress["t"]`` passes it)
    and, with ``respawn`` (``cmas run --respawn``, per-robot layout), the restart of every agent
    process that dies: the same command and parameters file, its log ``logs/<name>.restart-<k>.log``.
    A follower restarts from the speed it last published on its ``state`` topic (``speeds``, kept
    by ``cmas run``; ``-p initial_speed:=v`` after the parameters file), else from its
    ``initial_speed`` parameter; it decides nothing before its writers have their readers
    (``wait_for_readers``: the recorder discovers a new process's writers anew). ``records``: one
    dict per death, ``node`` (the robot), ``died_at`` and ``restarted_at`` (simulated s, as the
    runner's clock had them), ``how``."""

    def __init__(self, params_file: Path, logs: Path, env: dict, kills=(), respawn: bool = False, speeds=None):
        self.params_file, self.logs, self.env = params_file, logs, env
        self.pending = sorted(((float(at), str(robot)) for robot, at in kills), reverse=True)
        self.respawn = respawn
        self.speeds: dict[str, float] = speeds if speeds is not None else {}
        self.records: list[dict] = []
        self.restarts: dict[str, int] = {}

    @staticmethod
    def robot_of(child: Child) -> str | None:
        """The robot whose agent ``child`` holds alone (per-robot layout), else None."""
        agents = [n for n in child.nodes if n.endswith("/controller")]
        return agents[0].split("/")[1] if len(child.nodes) == 1 and agents else None

    def apply(self, children: list[Child], t: float, watch: PublisherWatch | None = None) -> None:
        """Kill what is due at simulated time ``t``; restart (``respawn``) every agent that died."""
        while self.pending and self.pending[-1][0] <= t + 1e-9:
            at, robot = self.pending.pop()
            for child in children:
                if not child.replaced and self.robot_of(child) == robot and child.process.poll() is None:
                    child.process.send_signal(signal.SIGKILL)
                    child.process.wait()
                    self.records.append({"node": robot, "died_at": t, "how": f"killed (faults: at {at:g} s)"})
                    print(f"run: fault: {robot} killed at t={t:.2f} s (scheduled at {at:g} s)", flush=True)
        if not self.respawn:
            return
        for child in list(children):
            agent = self.robot_of(child)
            if child.replaced or agent is None or child.plan is None or child.process.poll() is None:
                continue
            robot = agent
            record = next((r for r in self.records if r["node"] == robot and "restarted_at" not in r), None)
            if record is None:
                rc = child.process.returncode
                how = f"died (signal {signal.Signals(-rc).name})" if rc < 0 else f"died (exit code {rc})"
                record = {"node": robot, "died_at": t, "how": how}
                print(f"run: fault: {robot} {how} at t={t:.2f} s", flush=True)
                self.records.append(record)
            k = self.restarts[robot] = self.restarts.get(robot, 0) + 1
            plan = child.plan
            speed = self.speeds.get(robot)
            resume = ("-p", f"initial_speed:={speed!r}") if speed is not None and "follower" in plan.module else ()
            extra = ("-p", "wait_for_readers:=true", *resume)  # its messages only once the recorder has it
            new = spawn(
                plan.name, plan.module, plan.namespace, self.params_file, self.logs, self.env, plan.args,
                plan.on_orphan, log_name=f"{plan.name}.restart-{k}", ros_args=extra,
            )  # fmt: skip
            new.nodes, new.plan = plan.nodes, plan
            child.replaced = True
            children.append(new)
            record["restarted_at"] = t
            record["restart_speed"] = speed
            if watch is not None:
                watch.adopt(plan.nodes)
            resumed = f" from speed {speed:.4f} m/s (its last state)" if resume else ""
            print(f"run: fault: {robot} restarted at t={t:.2f} s{resumed} (log {new.log})", flush=True)


def teardown_timed_out(child: Child) -> bool:
    """Whether a child ended itself because its teardown hung after its data was flushed
    (cmas_common.runner.run_nodes): a warning, not a failure of the run."""

    return child.process.returncode == TEARDOWN_TIMED_OUT


def stop(children: list[Child], grace: float = 10.0) -> list[str]:
    """SIGINT each child, wait up to ``grace`` s, then SIGKILL what is left (and its process
    group: anything it started); return the names of the children that had to be killed, after
    saying so on stderr."""
    for child in children:
        if child.process.poll() is None:
            child.process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    killed = []
    for child in children:
        try:
            child.process.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.process.pid, signal.SIGKILL)  # its own session: its group is its own
            child.process.kill()
            child.process.wait()
            killed.append(child.name)
            print(f"run: warning: {child.name} did not stop within {grace:g} s of SIGINT: killed", file=sys.stderr)
    return killed


def close_ros(executor, node, context) -> None:
    """Shut down a runner's own executor, node and rclpy context, those that were made (None: not)."""
    if executor is not None:
        executor.shutdown()
    if node is not None:
        node.destroy_node()
    if context is not None:
        rclpy.try_shutdown(context=context)


def death_notice(child: Child, when: str) -> str:
    """One message for a node that died: which, how, when, and the end of its log."""
    rc = child.process.returncode
    how = f"killed by signal {signal.Signals(-rc).name}" if rc is not None and rc < 0 else f"exit code {rc}"
    return (
        f"{child.name}{child.held()} died ({how}) {when}; the other nodes were stopped. "
        f"Its log ({child.log}) ends:\n{child.tail()}"
    )


class CpuMeter:
    """User + system CPU seconds used so far by a set of child processes (Linux /proc). Each
    child's last reading is kept, so one that exited since still counts what it used until then
    (within one reading's interval): read often, as :func:`supervise` does."""

    def __init__(self, children):
        self.children = children
        self.seen: dict[int, float] = {}  # index of the child -> CPU seconds, last reading

    def read(self) -> float:
        tick = os.sysconf("SC_CLK_TCK")
        for i, child in enumerate(self.children):
            if child.process.returncode is not None:
                continue  # reaped: its pid may be reused; its last reading stands
            try:
                fields = Path(f"/proc/{child.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            self.seen[i] = (int(fields[11]) + int(fields[12])) / tick  # utime, stime
        return sum(self.seen.values())

    def by_child(self) -> dict[str, float]:
        """The last reading of each child, by its name (CPU seconds)."""
        return {self.children[i].name: seconds for i, seconds in self.seen.items()}


def check_alive(children) -> None:
    for child in children:
        rc = child.process.poll()
        if rc is not None:
            raise RunError(death_notice(child, "before the clock started"))
