"""The user's own ROS environment: what the calling shell exported cannot change the suite's
outcome (tests/conftest.py, scripts/test), and cmas meets a middleware that is not installed or
a home that cannot hold ROS logs with a line of its own (cmas_tools.launch.middleware)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO_ROOT, SCENARIOS, VENV, sanitize_environment

from cmas_tools.bag.writer import BagWriter
from cmas_tools.launch import middleware
from team_bag import write_steps

CMAS = REPO_ROOT / "scripts" / "cmas"
PAPER = SCENARIOS / "paper.yaml"
#: What a user's shell may export that, left alone, changes a test's outcome.
USER_EXPORTS = {
    "ROS_DOMAIN_ID": "60",
    "ROS_LOCALHOST_ONLY": "1",
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
    "ROS_STATIC_PEERS": "127.0.0.9",  # should one leak: loopback
    "RMW_IMPLEMENTATION": "rmw_nonexistent",
    "FASTRTPS_DEFAULT_PROFILES_FILE": "/nonexistent/profile.xml",
    "FASTDDS_DEFAULT_PROFILES_FILE": "/nonexistent/profile.xml",
    "ROS_LOG_DIR": "/dev/null/ros",
    "ROS_HOME": "/dev/null/ros_home",
    "RCUTILS_CONSOLE_OUTPUT_FORMAT": "{message}",
    "CMAS_DOMAIN_LEASE": "60",
}


# -- the suite's own environment -------------------------------------------------------------
def test_sanitize_environment_removes_the_users_ros_variables_and_keeps_the_rest():
    environ = {**USER_EXPORTS, "ROS_DISTRO": "jazzy", "HOME": "/home/u", "PATH": "/bin", "CMAS_TEST_DOMAINS": "1-9"}
    removed = sanitize_environment(environ)
    assert removed == sorted(USER_EXPORTS)
    assert environ == {
        "ROS_DISTRO": "jazzy",
        "HOME": "/home/u",
        "PATH": "/bin",
        "CMAS_TEST_DOMAINS": "1-9",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }


def test_the_session_holds_none_of_the_users_ros_variables(domain_id, ros_context):
    """Run by the next test inside a pytest session started with :data:`USER_EXPORTS` exported
    (and in this session as well): rclpy loaded, on the test's own domain, on loopback."""
    import rclpy

    for name in USER_EXPORTS:
        assert name not in os.environ or (name, os.environ[name]) in (
            ("ROS_DOMAIN_ID", str(domain_id)),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        ), name
    assert ros_context.get_domain_id() == domain_id
    assert rclpy.get_rmw_implementation_identifier() in middleware.installed_middlewares()


def test_a_test_may_set_ros_variables_in_process():
    """Code under test sets them without monkeypatch (``cmas run --hosts`` does, in-process); the next
    test must not see them (tests/conftest.py's ``ros_environment_restored``)."""
    os.environ["ROS_STATIC_PEERS"] = "127.0.0.9"
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"


def test_the_next_test_sees_the_sessions_ros_variables_again():
    assert "ROS_STATIC_PEERS" not in os.environ
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


@pytest.mark.ros
def test_a_session_started_with_the_users_ros_variables_exported_is_the_same(tmp_path):
    """pytest itself (not scripts/test, which unsets them first) with every variable of
    :data:`USER_EXPORTS` exported: tests/conftest.py removes them before rclpy loads (an
    ``RMW_IMPLEMENTATION`` not installed would end the session with rcl's exit 102)."""
    inner = f"{Path(__file__)}::test_the_session_holds_none_of_the_users_ros_variables"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", inner],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO_ROOT,
        env={**os.environ, **USER_EXPORTS},
    )
    assert result.returncode == 0 and "1 passed" in result.stdout, result.stdout + result.stderr


def test_scripts_test_unsets_the_users_ros_variables_before_pytest(tmp_path):
    """scripts/test passes pytest an environment without them (its pytest is a stand-in here)."""
    root = tmp_path / "repo"
    (root / "scripts").mkdir(parents=True)
    (root / ".venv" / "bin").mkdir(parents=True)
    (root / "scripts" / "test").write_bytes((REPO_ROOT / "scripts" / "test").read_bytes())
    (root / "scripts" / "test").chmod(0o755)
    dump = tmp_path / "environment.json"
    stand_in = root / ".venv" / "bin" / "python"
    stand_in.write_text(f"#!{sys.executable}\nimport json, os\njson.dump(dict(os.environ), open({str(dump)!r}, 'w'))\n")
    stand_in.chmod(0o755)
    result = subprocess.run(
        [str(root / "scripts" / "test"), "-q"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **USER_EXPORTS, "ROS_DISTRO": "jazzy"},
    )
    assert result.returncode == 0, result.stdout + result.stderr
    seen = json.loads(dump.read_text())
    assert seen["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and seen["ROS_DISTRO"] == "jazzy"
    left = {name for name in USER_EXPORTS if name.startswith(("ROS_", "RMW_", "FAST", "RCUTILS_")) and name in seen}
    assert left == {"ROS_AUTOMATIC_DISCOVERY_RANGE"}, left


# -- the middleware --------------------------------------------------------------------------
def fake_prefix(root: Path, registered: list[str], libraries: list[str]) -> Path:
    """An install prefix whose ament index registers ``registered`` as rmw_typesupport, with the
    libraries ``lib<name>.so`` of ``libraries``."""
    index = root / "share" / "ament_index" / "resource_index" / "rmw_typesupport"
    index.mkdir(parents=True)
    (root / "lib").mkdir()
    for name in registered:
        (index / name).write_text("rosidl_typesupport_c")
    for name in libraries:
        (root / "lib" / f"lib{name}.so").write_bytes(b"")
    return root


def test_the_installed_middlewares_are_the_registered_ones_whose_library_is_there(tmp_path):
    first = fake_prefix(tmp_path / "a", ["rmw_fastrtps_cpp", "rmw_implementation", "rmw_gone"], ["rmw_fastrtps_cpp"])
    second = fake_prefix(tmp_path / "b", ["rmw_cyclonedds_cpp", "rmw_fastrtps_cpp"], ["rmw_cyclonedds_cpp"])
    environ = {"AMENT_PREFIX_PATH": f"{first}:{second}:{tmp_path / 'missing'}"}
    assert middleware.installed_middlewares(environ) == ("rmw_cyclonedds_cpp", "rmw_fastrtps_cpp")
    assert middleware.installed_middlewares({}) == ()
    assert middleware.installed_middlewares() == ("rmw_fastrtps_cpp",), "this venv's"
    assert os.environ["AMENT_PREFIX_PATH"].split(":")[0] == str(VENV)


def test_a_middleware_that_is_not_installed_is_one_line_naming_the_installed_ones(tmp_path):
    prefix = fake_prefix(tmp_path / "p", ["rmw_fastrtps_cpp", "rmw_zenoh_cpp"], ["rmw_fastrtps_cpp", "rmw_zenoh_cpp"])
    environ = {"AMENT_PREFIX_PATH": str(prefix), "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert middleware.middleware_problem(environ) == (
        "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp (exported) is not an installed ROS middleware: installed here: "
        "rmw_fastrtps_cpp, rmw_zenoh_cpp (unset RMW_IMPLEMENTATION, or export one of them)"
    )
    with pytest.raises(middleware.UsageError, match="RMW_IMPLEMENTATION=rmw_cyclonedds_cpp"):
        middleware.check_middleware(environ)
    for fine in ({}, {"RMW_IMPLEMENTATION": ""}, {"RMW_IMPLEMENTATION": "rmw_zenoh_cpp"}):
        assert middleware.middleware_problem({"AMENT_PREFIX_PATH": str(prefix), **fine}) is None
    asserted = {"AMENT_PREFIX_PATH": str(prefix), "RCL_ASSERT_RMW_ID_MATCHES": "rmw_connextdds"}
    assert middleware.middleware_problem(asserted).startswith("RCL_ASSERT_RMW_ID_MATCHES=rmw_connextdds (exported)")
    assert "installed here: none" in middleware.middleware_problem({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})


def test_a_missing_middleware_is_forgotten_by_a_command_that_only_decodes(tmp_path):
    prefix = fake_prefix(tmp_path / "p", ["rmw_fastrtps_cpp"], ["rmw_fastrtps_cpp"])
    environ = {"AMENT_PREFIX_PATH": str(prefix), "RMW_IMPLEMENTATION": "rmw_nonexistent", "HOME": "/h"}
    assert middleware.forget_missing_middleware(environ) == ["RMW_IMPLEMENTATION=rmw_nonexistent"]
    assert environ == {"AMENT_PREFIX_PATH": str(prefix), "HOME": "/h"}
    installed = {"AMENT_PREFIX_PATH": str(prefix), "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    assert (
        middleware.forget_missing_middleware(installed) == [] and installed["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    )


@pytest.mark.parametrize(
    "module", ["cmas_tools.commands.report", "cmas_tools.commands.bag", "cmas_tools.launch.middleware"]
)
def test_the_commands_that_need_no_middleware_import_no_rclpy(module):
    probe = f"import sys, {module}; print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "[]", result.stdout + result.stderr


@pytest.fixture
def team_bag_folder(tmp_path) -> Path:
    """A team bag (a BagWriter's: no ROS), 400 control steps."""
    folder = tmp_path / "team"
    with BagWriter(folder, chunk_size=4096) as writer:
        write_steps(writer, 400)
    return folder


def test_report_and_bag_reindex_work_with_a_middleware_that_is_not_installed(team_bag_folder, tmp_path):
    env = {**os.environ, "RMW_IMPLEMENTATION": "rmw_nonexistent"}
    (team_bag_folder / "metadata.yaml").write_text("")  # something for reindex to do
    reindexed = subprocess.run(
        [str(CMAS), "bag", "reindex", str(team_bag_folder)], capture_output=True, text=True, timeout=120, env=env
    )
    assert reindexed.returncode == 0 and "wrote its metadata.yaml" in reindexed.stdout, reindexed.stderr
    report = subprocess.run(
        [str(CMAS), "report", str(team_bag_folder), "--out", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert report.returncode == 0 and "report: leader RMS" in report.stdout, report.stdout + report.stderr
    assert "rcl" not in report.stderr, report.stderr
    assert json.loads((tmp_path / "report" / "metrics.json").read_text())["leader"]["rms_x"] >= 0


# -- the ROS log folder ----------------------------------------------------------------------
def test_ros_logs_go_to_the_run_folder_unless_the_user_said_where(tmp_path):
    out = tmp_path / "run"
    expected = {"ROS_LOG_DIR": str(out / "logs" / "ros")}
    assert middleware.ros_log_environment(out, {"HOME": "/nonexistent"}) == expected
    assert middleware.ros_log_environment(out, {}) == expected
    assert middleware.ros_log_environment(Path("rel"), {})["ROS_LOG_DIR"] == str(Path.cwd() / "rel" / "logs" / "ros")
    assert middleware.ros_log_environment(out, {"ROS_LOG_DIR": "/var/log/ros"}) == {}
    assert middleware.ros_log_environment(out, {"ROS_HOME": "/srv/ros"}) == {}
    assert middleware.ros_log_environment(out, {"ROS_LOG_DIR": " "}) == expected
    assert not out.exists(), "nothing made"


# -- cmas run (once commands/run.py and cli.py call the functions above) -----------------------
@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.parametrize("home", ["a file", "unset"])
def test_a_run_without_a_usable_home_keeps_its_ros_logs_in_its_folder(tmp_path, domain_id, home):
    env = {k: v for k, v in os.environ.items() if k != "HOME"}
    if home == "a file":  # not writable even by root
        (tmp_path / "home").write_text("")
        env["HOME"] = str(tmp_path / "home")
    out = tmp_path / "run"
    result = subprocess.run(
        [str(CMAS), "run", "--scenario", PAPER, "--duration", "2", "--speed", "0", "--domain-id", str(domain_id)]
        + ["--no-viz", "--progress", "off", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "failed to initialize logging" not in result.stderr
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics.get("health")
    logs = list((out / "logs" / "ros").glob("*.log"))
    assert len(logs) >= 2, "the nodes' ROS logs, and cmas run's own, in the run folder"


def test_a_run_with_a_middleware_that_is_not_installed_is_one_line(tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [str(CMAS), "run", "--scenario", PAPER, "--duration", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "RMW_IMPLEMENTATION": "rmw_nonexistent"},
    )
    lines = result.stderr.splitlines()
    assert result.returncode == 1 and len(lines) == 1, result.stderr
    assert lines[0] == (
        "cmas run: error: RMW_IMPLEMENTATION=rmw_nonexistent (exported) is not an installed ROS middleware: "
        "installed here: rmw_fastrtps_cpp (unset RMW_IMPLEMENTATION, or export one of them)"
    )
    assert not out.exists()


def test_a_command_without_a_run_folder_logs_in_the_temporary_folder_when_home_cannot(tmp_path):
    """replay's live view starts ROS in its own process: with HOME unset, a file or an unwritable
    folder, and no ROS_LOG_DIR or ROS_HOME, its ROS logs go under the temporary folder."""
    from cmas_tools.launch.middleware import fallback_log_environment

    home = tmp_path / "home"
    home.mkdir()
    assert fallback_log_environment({"HOME": str(home)}, tmp_path) == {}, "a writable home: rcl's own folder"
    a_file = tmp_path / "file"
    a_file.write_text("")
    for environ in ({}, {"HOME": ""}, {"HOME": str(a_file)}):
        moved = fallback_log_environment(environ, tmp_path)
        assert moved == {"ROS_LOG_DIR": str(tmp_path / f"cmas-ros-log-{os.getuid()}")}, environ
    for chosen in ({"ROS_LOG_DIR": "/x"}, {"ROS_HOME": "/y"}):
        assert fallback_log_environment({"HOME": str(a_file), **chosen}, tmp_path) == {}
