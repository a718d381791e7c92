"""``cmas run --layout per-robot | one-process`` and ``--processes K``: which node runs in which
process, and nothing else changes: the same nodes (names, namespaces), topics, parameters, bag
content and, in lockstep, the same leader bit for bit, with no message lost.

The ROS runs use a generated 50-follower random tree (``cmas scenario generate --followers 50
--graph random-tree --seed 3``), 2 simulated seconds at ``--speed 0``, each layout run once per
module and checked by several tests. The per-robot layout runs 12 followers of the same command:
50 as 52 processes did not even finish discovery within cmas run's 60 s startup timeout here (102
s of wall time, 2.3 GB PSS over 53 processes; 12 followers: 13 s, 0.6 GB). The leader is the same
bit for bit whatever the team and the layout (it hears no follower), so it is compared with the
50-follower one-process run all the same.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from support import REPO_ROOT, SCENARIOS, descendants, leader_samples, next_domain_id

from cmas_tools.launch import team_process
from cmas_tools.launch.processes import (
    PLACEMENTS,
    RECORDER,
    SIMULATOR,
    Child,
    agent_blocks,
    death_notice,
    plan_processes,
    stop_grace,
)
from cmas_tools.scenario import load_scenario

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"
FOLLOWERS = 50
PER_ROBOT_FOLLOWERS = 12  # 52 processes are too slow and heavy for a test here (above)
DURATION = 2.0


def every_node(scenario) -> list[str]:
    return [RECORDER, SIMULATOR, *(f"/{robot}/controller" for robot in scenario.robot_ids)]


# -- the plan: which node in which process (no ROS traffic) ------------------------------------
@pytest.mark.parametrize(
    "layout,processes,placement",
    [
        ("per-robot", None, None),
        ("one-process", None, None),
        *(("grouped", k, placement) for k in (1, 2, 3, 6) for placement in PLACEMENTS),
    ],
)
def test_every_layout_holds_every_node_once(layout, processes, placement):
    scenario = load_scenario(PAPER)
    plans = plan_processes(scenario, layout, processes, placement)
    held = [node for plan in plans for node in plan.nodes]
    assert sorted(held) == sorted(every_node(scenario)), "each node of the run in exactly one process"
    assert len({plan.name for plan in plans}) == len(plans), "one log per process"
    for plan in plans:
        assert plan.on_orphan == (signal.SIGINT if RECORDER in plan.nodes else signal.SIGKILL), plan
        if plan.module == "cmas_tools.launch.team_process":  # what it builds is what the plan says
            assert team_process.node_names(team_process.parse_args(list(plan.args))) == list(plan.nodes), plan


def test_per_robot_starts_each_node_as_its_own_module():
    """The default layout is today's: a process per node, by the node's own module, in its namespace."""
    scenario = load_scenario(PAPER)
    plans = plan_processes(scenario, "per-robot")
    got = [(p.name, p.module, p.namespace, p.args) for p in plans]
    assert got == [
        ("recorder", "cmas_tools.bag.recorder_node", "/", ()),
        ("simulator", "cmas_sim.sim_node", "/", ()),
        ("leader", "cmas_leader.leader_node", "/leader", ()),
        *((f"follower_{i}", "cmas_follower.follower_node", f"/follower_{i}", ()) for i in range(1, 6)),
    ]
    assert [stop_grace(p.nodes) for p in plans] == [45.0] + [15.0] * 7, "the graces of before"


@pytest.mark.parametrize("processes", [1, 2, 4, 6])
def test_grouped_spreads_the_agents_in_contiguous_blocks(processes):
    scenario = load_scenario(PAPER)
    plans = plan_processes(scenario, "grouped", processes)
    agents = [p for p in plans if any(n.endswith("/controller") for n in p.nodes)]
    assert [p.name for p in agents] == [f"agents-{k}" for k in range(1, processes + 1)]
    blocks = [[n.removesuffix("/controller").lstrip("/") for n in p.nodes if n.endswith("/controller")] for p in agents]
    assert [robot for block in blocks for robot in block] == scenario.robot_ids, "in order, contiguous"
    sizes = [len(block) for block in blocks]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1, sizes
    where = {node: p.name for p in plans for node in p.nodes}
    assert where[SIMULATOR] == where[RECORDER] == "agents-1", "the simulator and the recorder with the first block"
    assert len(plans) == processes


def test_grouped_without_k_takes_the_usable_cores_at_most_the_agents(monkeypatch):
    from cmas_tools.commands.run.options import agent_processes

    scenario = load_scenario(PAPER)
    for cores, expected in ((1, 1), (2, 2), (64, 6)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid, n=cores: set(range(n)))
        assert agent_processes(SimpleNamespace(layout="grouped", processes=None), scenario) == expected
    assert agent_processes(SimpleNamespace(layout="one-process", processes=None), scenario) is None


@pytest.mark.parametrize("processes", [0, 7])
def test_more_processes_than_agents_is_refused(processes):
    with pytest.raises(ValueError, match=f"expected 1 to 6 processes for 6 agents, got {processes}"):
        agent_blocks(load_scenario(PAPER).robot_ids, processes)


def test_a_dead_group_process_names_the_nodes_it_held(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"])
    dead.wait()
    log = tmp_path / "agents-2.log"
    log.write_text("last words\n")
    nodes = ("/follower_3/controller", "/follower_4/controller")
    notice = death_notice(Child("agents-2", dead, log, nodes), "3.0 s after the start")
    assert notice.startswith(
        "agents-2 (holding /follower_3/controller, /follower_4/controller) died (killed by signal SIGKILL) 3.0 s"
    ), notice
    assert "last words" in notice
    alone = death_notice(Child("follower_3", dead, log, nodes[:1]), "now")
    assert alone.startswith("follower_3 died (killed by signal SIGKILL) now"), "a lone node's notice as before"


# -- the command line ------------------------------------------------------------------------
BAD_LAYOUTS = {
    "more processes than agents": (
        ["--processes", "7"],
        "--processes: expected at most 6 (the agents of paper: the leader and 5 followers), got 7",
    ),
    "no process": (["--processes", "0"], "--processes: expected a whole number of processes >= 1, got 0"),
    "not a number": (["--processes", "two"], "--processes: expected a whole number of processes >= 1, got two"),
    "one process and K": (["--one-process", "--processes", "2"], "it contradicts --one-process"),
    "per-robot and K": (["--layout", "per-robot", "--processes", "2"], "it contradicts --layout per-robot"),
    "per-robot and one process": (["--layout", "per-robot", "--one-process"], "it contradicts --layout per-robot"),
    "unknown layout": (["--layout", "rings"], "--layout: invalid choice: 'rings'"),
}


@pytest.mark.parametrize("case", list(BAD_LAYOUTS), ids=lambda c: c.replace(" ", "-"))
def test_a_bad_layout_is_one_usage_error_before_anything_starts(tmp_path, case):
    extra, words = BAD_LAYOUTS[case]
    out = tmp_path / "run"
    result = subprocess.run(
        [str(CMAS), "run", "--scenario", str(PAPER), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("cmas run: error:")]
    assert len(errors) == 1 and words in errors[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists() and not (tmp_path / "runs").exists(), "nothing made, nothing spawned"


# -- the runs --------------------------------------------------------------------------------
@dataclass
class LayoutRun:
    out: Path
    result: subprocess.CompletedProcess
    processes: dict[int, str]  # the run's node processes (pid -> command line) once it started
    nodes_seen: set[str]  # every node of the domain's graph seen while it ran (as `ros2 node list`)

    @property
    def metrics(self) -> dict:
        return json.loads((self.out / "bag" / "metrics.json").read_text())


LAYOUTS = {  # name: (cmas run arguments, followers)
    "per-robot": ((), PER_ROBOT_FOLLOWERS),
    "one-process": (("--one-process",), FOLLOWERS),
    "processes-2": (("--processes", "2"), FOLLOWERS),
}


def run_layout(scenario: Path, out: Path, layout: tuple[str, ...]) -> LayoutRun:
    """``cmas run`` of ``scenario`` in ``layout``; while it runs, its node processes (after the
    start) and the nodes on its domain (from a probe node of this test)."""
    import rclpy
    from rclpy.node import Node

    domain = next_domain_id()
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain)
    probe = Node("layout_probe", context=context)
    stdout = out.parent / f"{out.name}.stdout"
    command = [str(CMAS), "run", "--scenario", str(scenario), "--speed", "0", "--duration", f"{DURATION:g}"]
    command += ["--no-viz", "--progress", "off", "--domain-id", str(domain), "--out", str(out), *layout]
    seen: set[str] = set()
    processes: dict[int, str] = {}
    try:
        with open(stdout, "w") as sink:
            proc = subprocess.Popen(
                command,
                stdout=sink,
                stderr=subprocess.PIPE,
                text=True,
                env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
            )
        deadline = time.monotonic() + 280
        while proc.poll() is None and time.monotonic() < deadline:
            seen |= {f"{ns.rstrip('/')}/{name}" for name, ns in probe.get_node_names_and_namespaces()}
            if not processes and "run: started" in stdout.read_text():
                processes = {pid: args for pid, args in descendants(proc.pid).items() if f"--params-file {out}" in args}
            time.sleep(0.05)
        if proc.poll() is None:
            proc.kill()
        _, stderr = proc.communicate(timeout=60)
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    result = subprocess.CompletedProcess(command, proc.returncode, stdout.read_text(), stderr)
    return LayoutRun(out, result, processes, seen - {"/layout_probe"})


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    """The generated random tree of ``n`` followers, as ``scripts/cmas scenario generate`` writes
    it, made on first use."""
    made: dict[int, Path] = {}

    def of(n: int) -> Path:
        if n not in made:
            path = tmp_path_factory.mktemp("team") / f"team{n}.yaml"
            result = subprocess.run(
                [str(CMAS), "scenario", "generate", "--followers", str(n), "--graph", "random-tree"]
                + ["--seed", "3", "--out", str(path)],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert result.returncode == 0, result.stderr
            made[n] = path
        return made[n]

    return of


@pytest.fixture(scope="module")
def runs(team, tmp_path_factory):
    """Each layout's run, made on first use and kept for the module."""
    done: dict[str, LayoutRun] = {}

    def of(layout: str) -> LayoutRun:
        if layout not in done:
            args, followers = LAYOUTS[layout]
            done[layout] = run_layout(team(followers), tmp_path_factory.mktemp(layout) / "run", args)
        return done[layout]

    return of


def sent_counts(out: Path) -> dict[str, int]:
    sent: dict[str, int] = {}
    for stats in (out / "stats").glob("*.json"):
        sent.update(json.loads(stats.read_text()).get("published", {}))
    return sent


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_every_layout_runs_complete_with_no_message_lost(runs, layout):
    from cmas_tools.bag.reader import open_bag, topic_counts

    run = runs(layout)
    assert run.result.returncode == 0, run.result.stdout + run.result.stderr
    metrics = run.metrics
    assert metrics["status"] == "complete", metrics["health"]
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["health"]["lost"] == {}
    followers = LAYOUTS[layout][1]
    assert set(metrics["followers"]) == {f"follower_{k}" for k in range(1, followers + 1)}
    sent = sent_counts(run.out)
    # /clock, /tf, /tf_static, the tracking error; each robot's odom, cmd_vel, state, robot_description
    assert len(sent) == 4 + 4 * (followers + 1), sorted(sent)
    no_stop = {"/cmas/stop": 0}  # the team-wide stop's topic, recorded from the start, nothing sent on it
    assert topic_counts(open_bag(run.out / "bag")) == sent | no_stop, "the bag holds every message every node sent"
    name = {"per-robot": "per-robot", "one-process": "one-process", "processes-2": "grouped"}[layout]
    assert metrics["runtime"]["layout"] == name
    processes = {"per-robot": followers + 3, "one-process": 1, "processes-2": 2}[layout]  # the recorder, ...
    assert metrics["runtime"]["processes"] == processes, metrics["runtime"]
    assert f"run: layout {name}: {processes} process" in run.result.stdout


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.parametrize("layout", ["per-robot", "processes-2"])
def test_every_layout_gives_the_same_leader_bit_for_bit(runs, layout):
    reference, run = runs("one-process"), runs(layout)
    for result in (reference.result, run.result):
        assert result.returncode == 0, result.stdout + result.stderr
    # the per-robot team is smaller (above): the leader hears no follower, it is the same all the same
    for name, mine, theirs in zip(("t", "pose", "command"), leader_samples(run.out), leader_samples(reference.out)):
        assert len(mine) == round(DURATION * 50) + 1, name
        assert np.array_equal(mine, theirs), (
            f"leader {name} differs from one-process by {np.max(np.abs(mine - theirs))}"
        )


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.parametrize("layout", ["per-robot", "processes-2"])
def test_every_layout_shows_the_same_nodes(runs, team, layout):
    """`ros2 node list` (the graph a probe on the domain saw) is the run's nodes in every layout;
    for the same team, the nodes' own names in their statistics and their parameters too."""
    reference, run = runs("one-process"), runs(layout)
    for each in (reference, run):
        followers = LAYOUTS[layout if each is run else "one-process"][1]
        expected = {*every_node(load_scenario(team(followers))), "/cmas_run"}
        assert each.nodes_seen == expected, sorted(each.nodes_seen ^ expected)
    if LAYOUTS[layout][1] != FOLLOWERS:
        return  # another team: its names and parameters are not the 50 followers'

    def named(out: Path) -> dict[str, str]:
        return {p.stem: json.loads(p.read_text()).get("node") for p in (out / "stats").glob("*.json")}

    assert named(run.out) == named(reference.out)
    params = [yaml_of(r.out / "params.yaml") for r in (run, reference)]
    for p in params:  # the output folder differs; every other parameter is the same
        for values in p.values():
            for key in ("stats_file", "output"):
                values["ros__parameters"].pop(key, None)
    assert params[0] == params[1]


def yaml_of(path: Path) -> dict:
    import yaml

    return yaml.safe_load(path.read_text())


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_two_processes_hold_the_agents_and_record_what_one_process_records(runs, team):
    from cmas_tools.bag.reader import open_bag, topic_counts, topic_types

    run, reference = runs("processes-2"), runs("one-process")
    assert run.result.returncode == 0, run.result.stdout + run.result.stderr
    scenario = load_scenario(team(FOLLOWERS))
    holding = {pid: args for pid, args in run.processes.items() if "--leader " in args or "--followers " in args}
    assert len(run.processes) == 2 and len(holding) == 2, run.processes
    for robot in scenario.robot_ids:  # each agent in exactly one of them
        assert sum(f" {robot} " in f" {args} " for args in holding.values()) == 1, robot
    runtime = run.metrics["runtime"]
    assert runtime["agent_processes"] == 2 and runtime["processes"] == 2, runtime
    assert set(runtime["nodes_by_process"]) == {"agents-1", "agents-2"}
    mine, theirs = open_bag(run.out / "bag"), open_bag(reference.out / "bag")
    assert topic_types(mine) == topic_types(theirs)
    assert topic_counts(mine) == topic_counts(theirs)


# -- stopping a grouped run ------------------------------------------------------------------
# The simulator and the recorder share the first agents' process: it is stopped first (the
# simulator, its agents, then the recorder drain in the process), the other agents after; if
# cmas run dies, that process gets SIGINT (it closes the bag) and the others SIGKILL.
def start_grouped_run(tmp_path: Path, domain_id: int) -> tuple[subprocess.Popen, Path, dict[int, str]]:
    """A 30 s paper run in real time, ``--processes 2``; returns it once under way, with its
    output folder and its node processes (pid -> command line)."""
    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    command = [str(CMAS), "run", "--scenario", str(PAPER), "--speed", "1", "--duration", "30", "--no-viz"]
    command += ["--processes", "2", "--domain-id", str(domain_id), "--out", str(out), "--progress", "off"]
    with open(log, "w") as stdout_file:
        proc = subprocess.Popen(command, stdout=stdout_file, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and "run: started" not in log.read_text() and proc.poll() is None:
        time.sleep(0.2)
    if "run: started" not in log.read_text():
        proc.kill()
        pytest.fail(f"the run never started: {log.read_text()} {proc.communicate()[1]}")
    nodes = {pid: args for pid, args in descendants(proc.pid).items() if f"--params-file {out}" in args}
    assert len(nodes) == 2, nodes
    time.sleep(1.0)
    return proc, out, nodes


def assert_none_left_and_bag_finalized(nodes: dict[int, str], out: Path) -> dict:
    from support import alive

    from cmas_tools.bag.reader import open_bag, topic_counts

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and any(alive(pid, args) for pid, args in nodes.items()):
        time.sleep(0.2)
    assert {pid: a for pid, a in nodes.items() if alive(pid, a)} == {}, "processes of the run still running"
    assert topic_counts(open_bag(out / "bag"))["/clock"] > 5, "a finalized bag (a truncated one is refused)"
    return json.loads((out / "bag" / "metrics.json").read_text()) if (out / "bag" / "metrics.json").exists() else {}


@pytest.mark.ros
@pytest.mark.processes
def test_ctrl_c_stops_a_grouped_run_with_every_message_recorded(tmp_path, domain_id):
    """(SIGTERM and SIGHUP take the same path in cmas run: tests/tools/test_cli.py.)"""
    proc, out, nodes = start_grouped_run(tmp_path, domain_id)
    try:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    metrics = assert_none_left_and_bag_finalized(nodes, out)
    assert metrics["status"] == "interrupted", metrics.get("status")
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}, metrics["recording"]
    assert metrics["runtime"]["layout"] == "grouped" and metrics["runtime"]["agent_processes"] == 2


@pytest.mark.ros
@pytest.mark.processes
def test_the_processes_of_a_killed_grouped_run_stop_and_finalize_the_bag(tmp_path, domain_id):
    """SIGKILL of cmas run: the kernel sends the process holding the recorder SIGINT and kills the other."""
    proc, out, nodes = start_grouped_run(tmp_path, domain_id)
    proc.kill()
    proc.communicate(timeout=30)
    assert_none_left_and_bag_finalized(nodes, out)


@pytest.mark.ros
@pytest.mark.processes
def test_a_dead_group_process_stops_the_run_naming_its_nodes(tmp_path, domain_id):
    proc, out, nodes = start_grouped_run(tmp_path, domain_id)
    try:
        (second,) = [pid for pid, args in nodes.items() if "--followers follower_3 follower_4 follower_5" in args]
        os.kill(second, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2, stderr
    held = "/follower_3/controller, /follower_4/controller, /follower_5/controller"
    assert f"agents-2 (holding {held}) died (killed by signal SIGKILL)" in stderr, stderr
    metrics = assert_none_left_and_bag_finalized(nodes, out)
    assert metrics["status"] == "failed" and {"follower_3", "follower_4", "follower_5"} <= set(
        metrics["health"]["missing_stats"]
    ), metrics["health"]
