"""What the test modules share that is not a fixture (those are in conftest.py): the cleaned
environment, the repository's paths and data, each test's ROS domain id, an executor spun until a
condition holds, the ``cmas`` command run and its one error line read, the processes below a pid,
and bags cut down for a test.

Importing it (conftest does, first) removes the calling shell's ROS variables and points the
ament index at the venv, before anything can load rclpy.
"""

from __future__ import annotations

import os
import random
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

#: The variables of the calling shell that ROS, its middleware or its logging read, by prefix; the
#: suite removes them all (the ROS version apart), so a user's exported ``ROS_DOMAIN_ID``,
#: ``ROS_LOCALHOST_ONLY=1``, ``RMW_IMPLEMENTATION``, Fast DDS profile or log folder cannot change an
#: outcome. A test about one of them sets it itself (``monkeypatch``, or a child's ``env``).
USER_ROS_PREFIXES = ("ROS_", "RMW_", "RCL_", "RCUTILS_", "FASTDDS_", "FASTRTPS_", "CYCLONEDDS_", "ZENOH_")
USER_ROS_KEPT = frozenset({"ROS_DISTRO", "ROS_VERSION", "ROS_PYTHON_VERSION"})
#: cmas's own variables that change what a run does (a domain lease inherited from a parent
#: command, another placement of the grouped layout, another executor). ``CMAS_DOMAIN_REGISTRY``
#: stays: where the leases are kept changes no outcome.
USER_CMAS = ("CMAS_DOMAIN_LEASE", "CMAS_GROUPED_PLACEMENT", "CMAS_EXECUTOR")


def _is_ros_variable(name: str) -> bool:
    return (name.startswith(USER_ROS_PREFIXES) and name not in USER_ROS_KEPT) or name in USER_CMAS


def sanitize_environment(environ) -> list[str]:
    """Remove from ``environ`` every variable of :data:`USER_ROS_PREFIXES` (but
    :data:`USER_ROS_KEPT`) and :data:`USER_CMAS`; then DDS discovery stays on this machine
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). Returns the names removed."""
    removed = sorted(name for name in environ if _is_ros_variable(name))
    for name in removed:
        del environ[name]
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return removed


# Before anything can import rclpy (librcl reads RMW_IMPLEMENTATION as it loads).
sanitize_environment(os.environ)
os.environ.setdefault("MPLBACKEND", "Agg")

REPO_ROOT = Path(__file__).resolve().parents[1]
VENV = REPO_ROOT / ".venv"
os.environ["AMENT_PREFIX_PATH"] = str(VENV)

from cmas_common.resources import share_path  # noqa: E402 (after AMENT_PREFIX_PATH)

#: The shipped data, found as every cmas command finds it: through the ament index.
SCENARIOS = share_path("cmas_tools", "scenarios")
GAINS = share_path("cmas_leader", "gains")
SYNTHESIS_CONFIGS = share_path("cmas_leader", "config", "synthesis")


# Fast DDS maps a domain to UDP ports. The tests draw their ids from 1..63: a run given no domain
# takes the first free one from 64 on (cmas_tools.launch.domains), so the two never meet.
# ``CMAS_TEST_DOMAINS=LO-HI`` narrows the range (two pytest sessions on one machine give each its
# own). Under pytest-xdist each worker takes its own share of the range, so the workers' tests
# never share an id; within a share the ids are drawn in turn from an offset set by the pid, so
# concurrent sessions without a range of their own rarely meet.
def _test_domain_range() -> range:
    text = os.environ.get("CMAS_TEST_DOMAINS", "1-63")
    try:
        low, high = (int(part) for part in text.split("-"))
    except ValueError:
        raise pytest.UsageError(f"CMAS_TEST_DOMAINS={text!r}: expected LO-HI, e.g. 1-63") from None
    if not 1 <= low <= high <= 101:
        raise pytest.UsageError(f"CMAS_TEST_DOMAINS={text!r}: expected 1 <= LO <= HI <= 101")
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    ids = range(low, high + 1)
    share = len(ids) // workers
    if share < 2:
        raise pytest.UsageError(f"CMAS_TEST_DOMAINS={text!r} is too narrow for {workers} workers (2 ids each at least)")
    return ids[int(worker) * share : (int(worker) + 1) * share]


_domains = _test_domain_range()
_domain_ids = iter(
    _domains[(offset + k) % len(_domains)]
    for offset in [random.Random(os.getpid()).randrange(len(_domains))]
    for k in range(100_000)
)


def next_domain_id() -> int:
    """A ROS domain id of this session's range, the next in turn (reused only after the whole range)."""
    return next(_domain_ids)


def spin_until(executor, condition: Callable[[], bool], timeout: float = 10.0, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` seconds pass; return whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
    return condition()


CMAS = REPO_ROOT / "scripts" / "cmas"


#: Options of ``cmas run`` that choose the processes: without one, :func:`cmas_run` runs the team
#: in one process (about 3 s less start-up than a process per node; tests/tools/test_layouts.py
#: shows every layout gives the same run).
LAYOUT_OPTIONS = frozenset({"--layout", "--processes", "--one-process", "--hosts", "--external-robots", "--respawn"})


def cmas_run(out: Path, *args, timeout: float = 600) -> subprocess.CompletedProcess:
    """``cmas run --out OUT --progress off --no-viz ARGS...`` on loopback, to its end; its output
    captured. The team in one process unless ``args`` choose a layout (:data:`LAYOUT_OPTIONS`)."""
    words = [str(a) for a in args]
    if not LAYOUT_OPTIONS.intersection(words):
        words = ["--layout", "one-process", *words]
    return subprocess.run(
        [str(CMAS), "run", "--out", str(out), "--progress", "off", "--no-viz", *words],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )


def cmas_run_in_process(capsys, out: Path, *args) -> subprocess.CompletedProcess:
    """:func:`cmas_run`'s command through ``cmas run``'s ``main`` in this process, for input it
    refuses before any ROS traffic (no start-up of a few seconds); its exit code and output."""
    from cmas_tools.commands.run import main

    capsys.readouterr()
    code = main(["--out", str(out), "--progress", "off", "--no-viz", *map(str, args)])
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(["cmas", "run", *map(str, args)], code, captured.out, captured.err)


PAPER = SCENARIOS / "paper.yaml"


def cmas(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    """``scripts/cmas ARGS...`` on loopback (``env`` added to this process's), its output captured."""
    return subprocess.run(
        [str(CMAS), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **(env or {})},
    )


def one_error_line(result: subprocess.CompletedProcess, prefix: str) -> str:
    """The one stderr line of a refused command line (exit 1, no traceback)."""
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{prefix}: error: "), result.stderr
    return lines[0]


def descendants(pid: int) -> dict[int, str]:
    """Every process below ``pid`` (by parent pid, as ps shows them) -> its command line."""
    ps = subprocess.run(["ps", "-e", "-ww", "-o", "pid=,ppid=,args="], capture_output=True, text=True, check=True)
    table = ps.stdout
    rows = [line.split(None, 2) for line in table.splitlines() if line.strip()]
    children: dict[int, list[tuple[int, str]]] = {}
    for row in rows:
        children.setdefault(int(row[1]), []).append((int(row[0]), row[2] if len(row) > 2 else ""))
    found, todo = {}, [pid]
    while todo:
        for child, args in children.get(todo.pop(), []):
            found[child] = args
            todo.append(child)
    return found


def alive(pid: int, args: str) -> bool:
    """Whether ``pid`` still runs the same command line (a reused pid does not count)."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return False
    return cmdline == args.strip()


def copy_topics(source_bag: Path, target: Path, topics: set[str]) -> Path:
    """A bag folder with only ``topics`` of ``source_bag`` (raw bytes copied with the mcap library)."""
    from mcap.reader import make_reader

    from cmas_tools.bag.writer import BagWriter

    (mcap_file,) = source_bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        writer = BagWriter(target)
        for channel in summary.channels.values():
            if channel.topic in topics:
                writer.add_topic(
                    channel.topic,
                    summary.schemas[channel.schema_id].name,
                    channel.metadata.get("offered_qos_profiles", "[]"),
                    channel.metadata.get("topic_type_hash", ""),
                )
        for _, channel, message in reader.iter_messages(topics=sorted(topics)):
            writer.write(channel.topic, message.data, message.log_time, message.publish_time)
        writer.close()
    return target


def truncated_copy(source_bag: Path, target: Path) -> Path:
    """The first half of ``source_bag``'s MCAP file as ``target`` (a recorder killed mid-write)."""
    (mcap_file,) = source_bag.glob("*.mcap")
    data = mcap_file.read_bytes()
    target.write_bytes(data[: len(data) // 2])
    return target


def in_process(capsys, main, *argv) -> subprocess.CompletedProcess:
    """A subcommand's ``main(ARGV)`` in this process, as a completed process (its exit code and
    output): the CLI's error path without a start-up of a few seconds."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(list(argv), code, captured.out, captured.err)


def assert_one_clear_error(result: subprocess.CompletedProcess, prefix: str, *named: str) -> str:
    """:func:`one_error_line` of ``cmas <prefix>``, naming every word of ``named``."""
    line = one_error_line(result, f"cmas {prefix}")
    for word in named:
        assert word in line, f"{word!r} not in {line!r}"
    return line


def leader_samples(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leader's (t, pose, command) at every control step, from the run's bag."""
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    team = read_team(open_bag(out / "bag"))
    leader = team.agents[team.leader]
    return leader.t, leader.pose, leader.command
