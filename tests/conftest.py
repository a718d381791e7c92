"""Shared test fixtures: an isolated ROS context per test, on loopback, on a domain of its own.

Modelled on rclpy's own ``test/test_executor.py``: one ``Context`` per test,
``rclpy.init(context=ctx, domain_id=...)``, nodes created with ``context=ctx``, an executor on
that context spun until a condition holds or a deadline passes, then torn down.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from support import SCENARIOS, _is_ros_variable, cmas_run, next_domain_id, spin_until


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


@pytest.fixture
def spin():
    """The ``spin_until`` helper (tests/support.py), as a fixture."""
    return spin_until


@pytest.fixture(scope="module")
def run_folder(paper_lockstep_run) -> Path:
    """The session's 5 s lockstep paper mission recorded by ``cmas run`` as processes (the session's, below)."""
    out, result = paper_lockstep_run
    assert result.returncode == 0, result.stdout + result.stderr
    return out


@pytest.fixture(scope="session")
def paper_lockstep_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """A 5 s lockstep run (``cmas run --speed 0``) of the paper scenario as processes, made once per
    test session for every test that only reads it (its run folder and the completed process)."""
    out = tmp_path_factory.mktemp("paper_lockstep") / "run"
    scenario = SCENARIOS / "paper.yaml"
    return out, cmas_run(
        out,
        "--scenario",
        scenario,
        "--duration",
        5,
        "--speed",
        0,
        "--domain-id",
        next_domain_id(),
        "--layout",
        "per-robot",
    )
