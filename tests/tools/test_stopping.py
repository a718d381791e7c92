"""However ``cmas run`` is stopped, every process it started stops and the bag is finalized: a
second Ctrl-C during the stop, a SIGINT the shell had made ignored, and a SIGKILL of cmas run
itself (the kernel signals its nodes: PR_SET_PDEATHSIG)."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from support import CMAS, PAPER, alive, descendants

from cmas_tools.bag.reader import open_bag, topic_counts

pytestmark = [pytest.mark.ros, pytest.mark.processes]


def start_run(tmp_path: Path, domain_id: int, ignore_sigint: bool = False) -> tuple[subprocess.Popen, Path, Path]:
    """A 30 s paper run in real time, started as a user would; returns it once it is under way
    (its stdout says so), with its output folder and stdout file."""
    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    command = [str(CMAS), "run", "--scenario", str(PAPER), "--speed", "1", "--duration", "30", "--no-viz"]
    command += ["--domain-id", str(domain_id), "--out", str(out), "--progress", "off"]

    def as_a_background_job():  # what a non-interactive shell does to `cmd &`
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    with open(log, "w") as stdout_file:
        proc = subprocess.Popen(
            command,
            stdout=stdout_file,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=as_a_background_job if ignore_sigint else None,
        )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and "run: started" not in log.read_text() and proc.poll() is None:
        time.sleep(0.2)
    if "run: started" not in log.read_text():
        proc.kill()
        pytest.fail(f"the run never started: {log.read_text()} {proc.communicate()[1]}")
    time.sleep(1.0)
    return proc, out, log


def assert_stopped_and_finalized(proc_children: dict[int, str], out: Path) -> None:
    deadline = time.monotonic() + 60  # after a SIGKILL of cmas run its nodes stop on their own
    while time.monotonic() < deadline and any(alive(pid, args) for pid, args in proc_children.items()):
        time.sleep(0.2)
    survivors = {pid: args for pid, args in proc_children.items() if alive(pid, args)}
    assert survivors == {}, f"processes of the run still running: {survivors}"
    assert (out / "bag" / "metadata.yaml").is_file(), "the bag is finalized"
    assert topic_counts(open_bag(out / "bag"))["/clock"] > 5, "a complete bag (a truncated one is refused)"


def test_a_second_ctrl_c_does_not_cut_the_stop_short(tmp_path, domain_id):
    proc, out, log = start_run(tmp_path, domain_id)
    below = descendants(proc.pid)
    try:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.5)  # the stop is under way (the simulator, the agents, then the recorder)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert "already stopping the nodes and finalizing the bag (SIGINT noted)" in stderr, stderr
    assert "Traceback" not in stderr, stderr
    assert_stopped_and_finalized(below, out)
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "interrupted", metrics.get("status")


def test_sigint_stops_a_run_started_with_sigint_ignored(tmp_path, domain_id):
    """A background job of a script starts with SIGINT ignored; `kill -INT` must still stop it."""
    proc, out, log = start_run(tmp_path, domain_id, ignore_sigint=True)
    below = descendants(proc.pid)
    try:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert_stopped_and_finalized(below, out)


def test_the_nodes_of_a_killed_cmas_run_stop_and_finalize_the_bag(tmp_path, domain_id):
    """SIGKILL leaves cmas run no chance to stop anything: the kernel sends its recorder SIGINT
    (it drains and closes the bag) and kills its other nodes (PR_SET_PDEATHSIG)."""
    proc, out, log = start_run(tmp_path, domain_id)
    below = descendants(proc.pid)
    assert sum(f"--params-file {out}" in args for args in below.values()) == 8, below
    proc.kill()
    proc.communicate(timeout=30)
    assert_stopped_and_finalized(below, out)


def test_a_child_that_ignores_sigint_is_killed_after_its_grace_with_its_group_and_named(tmp_path, capsys):
    """``stop``: SIGINT, the grace, then SIGKILL of the child and of what it started; the child is
    named on stderr and in the result, a child that stopped in time is not."""
    import sys

    from cmas_tools.launch.processes import Child, stop

    stubborn_code = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "grandchild = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)'])\n"
        "print(grandchild.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    stubborn = subprocess.Popen(
        [sys.executable, "-c", stubborn_code], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    polite = subprocess.Popen(
        [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert stubborn.stdout is not None and polite.stdout is not None
    grandchild = int(stubborn.stdout.readline())
    # a SIGINT before the interpreter is up is a start-up failure (exit 1), not the stop under test
    assert polite.stdout.readline().strip() == "up"
    children = [Child("polite", polite, tmp_path / "p.log"), Child("stubborn", stubborn, tmp_path / "s.log")]
    started = time.monotonic()
    assert stop(children, grace=1.0) == ["stubborn"]
    assert time.monotonic() - started < 10
    assert polite.returncode == -signal.SIGINT and stubborn.returncode == -signal.SIGKILL
    assert "run: warning: stubborn did not stop within 1 s of SIGINT: killed" in capsys.readouterr().err
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and running(grandchild):
        time.sleep(0.05)
    assert not running(grandchild), "what the stubborn child started was killed with it"


def running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def test_a_signal_after_the_missions_end_keeps_the_result_and_gives_its_exit_code(tmp_path, domain_id):
    """SIGINT once the simulator has ended the mission (it wrote its statistics and exits), while
    cmas run stops the agents and the recorder finalizes the bag: the run's figures say complete,
    metrics.json names the signal, the exit code is the signal's."""
    out = tmp_path / "run"
    command = [str(CMAS), "run", "--scenario", str(PAPER), "--speed", "0", "--duration", "2", "--no-viz"]
    command += ["--domain-id", str(domain_id), "--out", str(out), "--progress", "off"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and not (out / "stats" / "simulator.json").exists() and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before the mission's statistics appeared"
        time.sleep(0.4)  # the runner has seen the simulator exit: the close is under way
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr, stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]["reasons"]
    assert metrics["runtime"]["signal_during_close"] == "SIGINT"
    assert "after the mission's end" in stderr and "the result stands (complete)" in stderr, stderr
    assert "run: status: complete" in stdout


def test_the_team_wide_stop_ends_a_simulated_run_stopped(tmp_path, domain_id, ros_context, executor):
    """/cmas/stop works in a simulated run too: every agent stops deciding and sends the stop on
    once, cmas run ends the run (the simulator, the agents, the recorder in order) with the status
    stopped."""
    from std_msgs.msg import Empty

    proc, out, log = start_run(tmp_path, domain_id)
    try:
        node = __import__("rclpy").create_node("operator", context=ros_context)
        executor.add_node(node)
        stop = node.create_publisher(Empty, "/cmas/stop", 10)
        listening = 6 + 2  # the leader and five followers, the recorder, cmas run
        deadline = time.monotonic() + 30
        while stop.get_subscription_count() < listening and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        stop.publish(Empty())
        executor.spin_once(timeout_sec=0.5)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    text = log.read_text()
    assert proc.returncode == 2, text + stderr
    assert "run: status: stopped" in text and "team_stop: " in text and "leader at t=" in text, text
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "stopped" and len(metrics["health"]["team_stop"]) == 6
    assert not metrics["health"]["extra_commands"], "in lockstep the stop's zeros answer the steps"
    assert not metrics["health"]["commands_missing"], "and a stopped agent still answers each one"
    check = subprocess.run(
        [str(CMAS), "replay", str(out / "bag"), "--check-controller"], capture_output=True, text=True, timeout=120
    )
    assert check.returncode == 0 and "replay check: PASS" in check.stdout, check.stdout + check.stderr
    assert "after the last decision (the mission's end or a team stop) not recomputed" in check.stdout
    # the operator's stop, each agent's sending it on, cmas run's
    assert metrics["recording"]["recorded"]["/cmas/stop"] == 1 + 6 + 1


def test_cmas_run_sends_the_stop_on_once_for_the_nodes_that_missed_the_sender(ros_context, executor):
    """A reader that had not matched the operator's new writer misses a volatile stop; cmas run (as
    every agent) sends it on once from its own writer, matched since before the start."""
    from std_msgs.msg import Empty

    from cmas_tools.launch.supervision import TeamStopWatch

    rclpy = __import__("rclpy")
    runner, listener = (rclpy.create_node(name, context=ros_context) for name in ("cmas_run", "listener"))
    for node in (runner, listener):
        executor.add_node(node)
    watch, heard = TeamStopWatch(runner), []
    listener.create_subscription(Empty, "/cmas/stop", heard.append, 10)
    deadline = time.monotonic() + 10
    while watch.publisher.get_subscription_count() < 2 and time.monotonic() < deadline:  # its own and the listener
        executor.spin_once(timeout_sec=0.05)
    assert watch.outcome() is None
    watch._on_stop(Empty())  # as the operator's stop arrives
    watch._on_stop(Empty())  # and a second one, or an agent's sending it on
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert len(heard) == 1, "sent on once"
    assert watch.heard == 3 and watch.outcome() is not None, "its own sending it on is heard too"
