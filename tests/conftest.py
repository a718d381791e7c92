"""Shared test fixtures: an isolated ROS context per test, on loopback, on a domain of its own.

Modelled on rclpy's own ``test/test_executor.py``: one ``Context`` per test,
``rclpy.init(context=ctx, domain_id=...)``, nodes created with ``context=ctx``, an executor on
that context spun until a condition holds or a deadline passes, then torn down.
"""

from __future__ import annotations

import os
import random
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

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


@pytest.fixture(autouse=True)
def ros_environment_restored():
    """After every test, the ROS variables of this process are the session's again (code under
    test may set them in-process, as ``cmas run --hosts`` applies ``ROS_STATIC_PEERS`` to its own
    process, and ``monkeypatch.delenv`` of an absent variable restores nothing)."""
    before = {name: value for name, value in os.environ.items() if _is_ros_variable(name)}
    yield
    for name in [name for name in os.environ if _is_ros_variable(name) and name not in before]:
        del os.environ[name]
    os.environ.update(before)


def next_domain_id() -> int:
    """A ROS domain id of this session's range, the next in turn (reused only after the whole range)."""
    return next(_domain_ids)


@pytest.fixture
def domain_id(monkeypatch) -> int:
    """A fresh ROS_DOMAIN_ID, also exported for any subprocess the test starts."""
    did = next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return did


@pytest.fixture
def ros_context(domain_id):
    """An initialised rclpy ``Context`` of this test alone; shut down and destroyed afterwards."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
        context.destroy()


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on the test's context (shut down in teardown)."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


def spin_until(executor, condition: Callable[[], bool], timeout: float = 10.0, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` seconds pass; return whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
    return condition()


@pytest.fixture
def spin():
    """The ``spin_until`` helper, as a fixture for tests that prefer not to import conftest."""
    return spin_until


CMAS = REPO_ROOT / "scripts" / "cmas"


def cmas_run(out: Path, *args, timeout: float = 600) -> subprocess.CompletedProcess:
    """``cmas run --out OUT --progress off --no-viz ARGS...`` on loopback, to its end; its output captured."""
    return subprocess.run(
        [str(CMAS), "run", "--out", str(out), "--progress", "off", "--no-viz", *map(str, args)],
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


@pytest.fixture(scope="session")
def paper_lockstep_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """A 5 s lockstep run (``cmas run --speed 0``) of the paper scenario as processes, made once per
    test session for every test that only reads it (its run folder and the completed process)."""
    out = tmp_path_factory.mktemp("paper_lockstep") / "run"
    scenario = SCENARIOS / "paper.yaml"
    return out, cmas_run(out, "--scenario", scenario, "--duration", 5, "--speed", 0, "--domain-id", next_domain_id())
