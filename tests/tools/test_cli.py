"""The conventions of every ``cmas`` subcommand (cmas_tools.usage): exit codes, one-line errors,
``--help``, one ``--domain-id`` check, and signals that unwind (SIGTERM 143, SIGHUP 129, SIGINT 130)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from support import CMAS, PAPER, alive, cmas, descendants, one_error_line

SUBCOMMANDS = ["synth", "certify", "offline", "run", "replay", "report", "compare", "bag", "scenario", "sweep"]


#: subcommand -> (a bad command line, what its one error line must name)
BAD_ARGUMENT = {
    "synth": (["--verify", "gains.json", "--solver", "cplex"], "--solver: invalid choice: 'cplex'"),
    "certify": (["--scenario", PAPER, "--horizon", "0"], "--horizon: expected a positive number of seconds, got 0"),
    "offline": (["--scenario", PAPER, "--duration", "-1"], "--duration: expected a positive number of seconds, got -1"),
    "run": (["--speed", "fast"], "--speed: invalid float value: 'fast'"),
    "replay": (["bag", "--queue-depth", "0"], "--queue-depth: expected 1..2147483647, got 0"),
    "report": (["bag", "--colour"], "unrecognized arguments: --colour"),
    "compare": (["--timeout", "0"], "--timeout: expected a positive number of seconds, got 0"),
    "bag": (["reindex", "x", "--colour"], "unrecognized arguments: --colour"),
    "scenario": (["generate", "--followers", "0", "--graph", "chain", "--out", "x.yaml"], "--followers"),
    "sweep": (["spec.yaml", "--workers", "0"], "--workers: expected 1..256, got 0"),
}


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_a_bad_argument_is_one_line_and_exit_1(name, tmp_path):
    argv, named = BAD_ARGUMENT[name]
    out = ["--out", tmp_path / "out"] if name in ("run", "compare", "sweep") else []
    result = cmas(name, *argv, *out)
    assert named in one_error_line(result, f"cmas {name}"), result.stderr
    assert not (tmp_path / "out").exists(), "a refused command line writes nothing"


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_unknown_option_is_one_line_and_exit_1(name):
    """Not argparse's exit 2 (which means a negative answer here), whichever subcommand."""
    positional = {
        "replay": ["bag"],
        "report": ["bag"],
        "bag": ["reindex", "bag"],
        "sweep": ["s.yaml", "--out", "o"],
    }.get(name, [])
    if name == "scenario":
        positional = ["generate", "--followers", "3", "--graph", "chain", "--out", "x.yaml"]
    extra = (
        ["--verify", "g.json"] if name == "synth" else ["--scenario", PAPER] if name in ("offline", "certify") else []
    )
    line = one_error_line(cmas(name, *positional, *extra, "--no-such-option"), f"cmas {name}")
    assert "--no-such-option" in line


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_help_exits_0(name):
    result = cmas(name, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: cmas {name}") and result.stderr == ""


#: what a refused input must not wait for: the solver and the slowest scientific imports
HEAVY_MODULES = ("cvxpy", "scipy.interpolate", "scipy.sparse", "matplotlib")


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--scenario", "missing.yaml"],
        ["run", "--scenario", PAPER, "--gains", "missing.json"],
        ["synth", "--config", "missing.yaml", "--out", "g.json"],
        ["offline", "--scenario", "missing.yaml"],
    ],
    ids=["run-scenario", "run-gains", "synth", "offline"],
)
def test_a_refused_input_loads_no_solver_and_no_plotting(argv, tmp_path):
    """Bad input is refused before CVXPY, scipy's splines or matplotlib load (each costs about a second)."""
    probe = (
        "import sys; from cmas_tools.cli import main; code = main(sys.argv[1:]); "
        f"print(code, [m for m in {HEAVY_MODULES!r} if m in sys.modules])"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe, *map(str, argv)], capture_output=True, text=True, cwd=tmp_path, timeout=60
    )
    assert result.stdout.split(None, 1) == ["1", "[]\n"], (result.stdout, result.stderr)


def test_cmas_help_prints_the_convention():
    result = cmas("--help")
    assert result.returncode == 0 and result.stderr == ""
    for line in (
        "exit codes:",
        "1    bad input",
        "2    the job ran and its answer is negative",
        "129  stopped by SIGHUP, 130 by SIGINT (Ctrl-C), 143 by SIGTERM",
        "--domain-id N, 0..101",
    ):
        assert line in result.stdout, line
    for name in SUBCOMMANDS:
        assert f"  {name} " in result.stdout


def test_unknown_or_missing_subcommand_exits_1():
    line = one_error_line(cmas("frobnicate"), "cmas")
    assert "unknown command 'frobnicate'" in line and "run" in line
    assert "no command given" in one_error_line(cmas(), "cmas")


@pytest.mark.parametrize("value", ["102", "-1", "abc", "64.5"])
@pytest.mark.parametrize("name", ["run", "replay", "compare"])
def test_a_bad_domain_id_is_refused_alike(name, value, tmp_path):
    positional = [tmp_path / "bag"] if name == "replay" else []
    line = one_error_line(cmas(name, *positional, "--domain-id", value), f"cmas {name}")
    assert line == f"cmas {name}: error: --domain-id: expected 0..101, got {value}"


@pytest.mark.parametrize("name", ["run", "replay", "compare"])
def test_a_bad_ros_domain_id_in_the_environment_is_named(name, tmp_path):
    argv = [tmp_path / "bag"] if name == "replay" else ["--out", tmp_path / "out"]
    line = one_error_line(cmas(name, *argv, env={"ROS_DOMAIN_ID": "150"}), f"cmas {name}")
    assert line == f"cmas {name}: error: ROS_DOMAIN_ID (the --domain-id default): expected 0..101, got 150"
    assert not (tmp_path / "out").exists()


# -- in process: the one --domain-id definition and the signal handling ---------------------------
def test_domain_id_default_is_the_environment_or_64(monkeypatch):
    from cmas_tools.usage import DEFAULT_DOMAIN_ID, ArgumentParser, UsageError

    parser = ArgumentParser(prog="cmas test")
    parser.add_domain_id_argument("of the test")
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert DEFAULT_DOMAIN_ID == 64 and parser.parse_args([]).domain_id == 64
    monkeypatch.setenv("ROS_DOMAIN_ID", "")
    assert parser.parse_args([]).domain_id == 64, "an empty ROS_DOMAIN_ID is unset, as for ROS"
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert parser.parse_args([]).domain_id == 7
    assert parser.parse_args(["--domain-id", "0"]).domain_id == 0
    assert parser.parse_args(["--domain-id", "101"]).domain_id == 101
    monkeypatch.setenv("ROS_DOMAIN_ID", "200")
    assert parser.parse_args(["--domain-id", "5"]).domain_id == 5, "the option wins over a bad environment"
    with pytest.raises(UsageError, match=r"ROS_DOMAIN_ID .*expected 0\.\.101, got 200"):
        parser.parse_args([])


def _signal_soon(signum: int, delay: float = 0.2) -> None:
    threading.Timer(delay, os.kill, (os.getpid(), signum)).start()


@pytest.mark.parametrize("signum,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_a_signal_unwinds_the_subcommand_and_gives_its_exit_code(signum, code, capsys):
    from cmas_tools.usage import run_subcommand

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    cleaned = []

    def body(argv):
        try:
            _signal_soon(signum)
            time.sleep(10)
            return 0
        finally:
            cleaned.append(True)

    started = time.monotonic()
    assert run_subcommand("test", body, []) == code
    assert time.monotonic() - started < 5 and cleaned == [True], "the finally-block ran, at once"
    assert capsys.readouterr().err == f"cmas test: interrupted by {signal.Signals(signum).name}\n"
    assert {s: signal.getsignal(s) for s in before} == before, "the previous handlers are back"


def test_an_ignored_sighup_stays_ignored():
    """Under ``nohup`` SIGHUP is ignored: the subcommand goes on."""
    from cmas_tools.usage import run_subcommand

    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:

        def body(argv):
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.3)
            return 0

        assert run_subcommand("test", body, []) == 0
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_compare_passes_a_signal_on_to_its_run_and_waits_for_it(tmp_path):
    """SIGTERM to ``cmas compare``: the ``cmas run`` under way gets SIGTERM too and finishes
    (here a stand-in that notes the signal and takes 1 s to stop) before compare exits 143."""
    from cmas_tools.commands.compare import run_one
    from cmas_tools.usage import run_subcommand

    ready, noted = tmp_path / "ready", tmp_path / "noted"
    stand_in = (
        f"import pathlib, signal, sys, time\n"
        f"def stop(signum, frame):\n"
        f"    time.sleep(1.0)\n"
        f"    pathlib.Path({str(noted)!r}).write_text(signal.Signals(signum).name)\n"
        f"    sys.exit(143)\n"
        f"signal.signal(signal.SIGTERM, stop)\n"
        f"pathlib.Path({str(ready)!r}).write_text('')\n"
        f"time.sleep(60)\n"
    )

    def body(argv):
        def when_ready():
            deadline = time.monotonic() + 30
            while not ready.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=when_ready, daemon=True).start()
        return run_one("stand-in", [sys.executable, "-c", stand_in], timeout=60)[0]

    assert run_subcommand("compare", body, []) == 143
    assert noted.read_text() == "SIGTERM", "the run got the signal and finished before compare went on"


def test_compare_stops_a_run_that_times_out_with_sigterm(tmp_path):
    from cmas_tools.commands.compare import run_one

    noted = tmp_path / "noted"
    stand_in = (
        f"import pathlib, signal, sys, time\n"
        f"def stop(signum, frame):\n"
        f"    pathlib.Path({str(noted)!r}).write_text('TERM')\n"
        f"    sys.exit(0)\n"
        f"signal.signal(signal.SIGTERM, stop)\n"
        f"time.sleep(60)\n"
    )
    code, message = run_one("stand-in", [sys.executable, "-c", stand_in], timeout=3.0)
    assert code == 1 and message == "did not finish within 3 s"
    assert noted.read_text() == "TERM"


# -- SIGTERM to a real run ---------------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize("signum,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_stops_a_run_finalizes_its_bag_and_leaves_no_process(tmp_path, domain_id, signum, code):
    out, log = tmp_path / "run", tmp_path / "stdout.txt"
    with open(log, "w") as stdout_file:
        proc = subprocess.Popen(
            [
                str(CMAS),
                "run",
                "--scenario",
                str(PAPER),
                "--speed",
                "1",
                "--duration",
                "30",
                "--no-viz",
                "--domain-id",
                str(domain_id),
                "--out",
                str(out),
                "--progress",
                "off",
            ],
            stdout=stdout_file,
            stderr=subprocess.PIPE,
            text=True,
        )
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and "run: started" not in log.read_text() and proc.poll() is None:
            time.sleep(0.2)
        assert "run: started" in log.read_text(), f"the run never started: {log.read_text()}"
        below = descendants(proc.pid)
        assert sum(f"--params-file {out}" in args for args in below.values()) == 8, below  # recorder, sim, 6 robots
        time.sleep(1.0)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    name = signal.Signals(signum).name
    assert proc.returncode == code, log.read_text() + stderr
    assert f"run: interrupted by {name}: stopping the nodes and finalizing the bag" in stderr, stderr
    assert "Traceback" not in stderr, stderr
    assert (out / "bag" / "metadata.yaml").is_file()
    assert json.loads((out / "bag" / "metrics.json").read_text())["status"] == "interrupted"
    from cmas_tools.bag.reader import open_bag, topic_counts

    assert topic_counts(open_bag(out / "bag"))["/clock"] > 5, "a finalized bag (a truncated one is refused)"
    survivors = {pid: args for pid, args in below.items() if alive(pid, args)}
    assert survivors == {}, f"children left running: {survivors}"
    left = subprocess.run(["pgrep", "-f", f"--params-file {out}"], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes of the run still running: {left}"
