"""The workspace as a ROS user builds it: a plain (non-symlink) ``colcon build``, the installed
``cmas`` (what ``ros2 run cmas_tools cmas`` executes) from a working directory of its own, and
``colcon test`` running each package's tests; plus the packaging those rely on (setup.py, setup.cfg,
package.xml), checked without building.

The venv holds editable installs of the same packages, but they cannot shadow the install space:
setuptools' editable finders sit at the end of ``sys.meta_path``, after the path finder, and
sourcing ``install/setup.bash`` puts every package's install ``site-packages`` on PYTHONPATH, ahead of
the venv's. The test checks it anyway: every cmas module must import from the install space.
"""

from __future__ import annotations

import ast
import configparser
import importlib.util
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from support import REPO_ROOT, VENV

SRC = REPO_ROOT / "ros2_ws" / "src"
#: The ament_python packages and the folder of tests/ that each one's ``colcon test`` runs.
PYTHON_PACKAGES = {
    "cmas_common": "common",
    "cmas_leader": "leader",
    "cmas_follower": "follower",
    "cmas_sim": "sim",
    "cmas_tools": "tools",
}
#: Data each package installs under share/<package>/ (setup.py data_files).
DATA = [
    ("cmas_leader", "gains"),
    ("cmas_leader", "config/synthesis"),
    ("cmas_tools", "scenarios"),
    ("cmas_tools", "config"),
]
#: Python modules that are not ROS packages, and their rosdep keys (a ROS package's module is its name).
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "cvxpy": "python3-cvxpy-pip",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "rosbags": "python3-rosbags-pip",
    "pytest": "python3-pytest",
    "dask": "python3-dask",
    "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets",
    "mujoco": "python3-mujoco-pip",
}
#: Run dependencies that no module imports by their own name: CVXPY's solvers, chosen by name;
#: Dask's distributed scheduler.
UNIMPORTED = {
    "cmas_leader": {"python3-clarabel-pip", "python3-scs-pip"},
    "cmas_tools": {"python3-distributed"},  # imported as dask.distributed
}

BUILD_TIMEOUT = 600


# --- the packaging, without a build ------------------------------------------------------------


def dependencies(package: str) -> dict[str, set[str]]:
    """The keys of a package.xml by kind: ``run`` (depend, exec_depend) and ``test`` (test_depend)."""
    root = ET.parse(SRC / package / "package.xml").getroot()
    keys = {
        kind: {e.text.strip() for e in root.iter(kind) if e.text} for kind in ("depend", "exec_depend", "test_depend")
    }
    return {"run": keys["depend"] | keys["exec_depend"], "test": keys["test_depend"]}


def imported_modules(folder: Path) -> dict[str, str]:
    """Top-level modules imported anywhere under ``folder`` (absolute imports, stdlib left out),
    each with one file that imports it."""
    found: dict[str, str] = {}
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.partition(".")[0]
                if top not in sys.stdlib_module_names:
                    found.setdefault(top, str(path.relative_to(REPO_ROOT)))
    return found


@pytest.mark.parametrize("package", sorted(PYTHON_PACKAGES))
def test_package_xml_lists_what_the_package_imports(package):
    """Every module a package imports is a run dependency under its rosdep key (so ``rosdep install``
    finds it), no Python dependency is listed that nothing imports, and what its tests import
    from outside ROS is a run or test dependency."""
    deps = dependencies(package)
    imports = imported_modules(SRC / package / package)
    imports.pop(package, None)
    missing = sorted(
        f"{ROSDEP_KEYS.get(m, m)} (import {m}: {f})"
        for m, f in imports.items()
        if ROSDEP_KEYS.get(m, m) not in deps["run"]
    )
    assert not missing, f"{package}/package.xml lacks an <exec_depend> for: {missing}"
    used = {ROSDEP_KEYS.get(m, m) for m in imports} | UNIMPORTED.get(package, set())
    unused = {k for k in deps["run"] if k.startswith("python3-") and k not in used}
    assert not unused, f"{package}/package.xml lists Python dependencies that no module imports: {sorted(unused)}"
    test_imports = imported_modules(REPO_ROOT / "tests" / PYTHON_PACKAGES[package])
    missing_test = {
        f"{ROSDEP_KEYS[m]} (import {m}: {f})"
        for m, f in test_imports.items()
        if m in ROSDEP_KEYS and ROSDEP_KEYS[m] not in deps["run"] | deps["test"]
    }
    assert not missing_test, f"{package}/package.xml lacks a <test_depend> for: {sorted(missing_test)}"


@pytest.mark.parametrize("package", sorted(PYTHON_PACKAGES))
def test_colcon_test_runs_the_package_tests_with_the_pytest_ini_options(package):
    """colcon's pytest step runs only for a package naming pytest as a test requirement, and runs
    ``python -m pytest`` in the package's source folder, where the setup.cfg section is pytest's
    configuration: it must point at the package's tests and carry pytest.ini's options."""
    setup_py = ast.parse((SRC / package / "setup.py").read_text())
    extras = [
        ast.literal_eval(k.value)
        for n in ast.walk(setup_py)
        if isinstance(n, ast.Call)
        for k in n.keywords
        if k.arg == "extras_require"
    ]
    assert extras and "pytest" in extras[0].get("test", []), (
        f"{package}/setup.py: no extras_require={{'test': ['pytest']}}"
    )
    ini = configparser.ConfigParser(interpolation=None)
    ini.read(REPO_ROOT / "pytest.ini")
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(SRC / package / "setup.cfg")
    assert cfg.has_section("tool:pytest"), f"{package}/setup.cfg has no [tool:pytest] section"
    section = dict(cfg["tool:pytest"])
    testpaths = (SRC / package / section.pop("testpaths")).resolve()
    assert testpaths == REPO_ROOT / "tests" / PYTHON_PACKAGES[package] and testpaths.is_dir(), testpaths
    expected = {k: v for k, v in ini["pytest"].items() if k != "testpaths"}
    assert section == expected, f"{package}/setup.cfg [tool:pytest] differs from pytest.ini (copy pytest.ini's options)"


# --- a plain colcon build, used as a ROS user would ---------------------------------------------


def colcon_env(home: Path) -> dict[str, str]:
    """The environment of a build against the venv's ROS wheels, as the machine's notes describe it;
    no PYTHONPATH, no user colcon defaults, ROS logs kept out of the home folder."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "COLCON_DEFAULTS_FILE")}
    env.update(
        PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
        AMENT_PREFIX_PATH=str(VENV),
        CMAKE_PREFIX_PATH=str(VENV),
        COLCON_HOME=str(home / "colcon_home"),
        ROS_HOME=str(home / "ros_home"),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        MPLBACKEND="Agg",
    )
    return env


def files(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``root`` (Python's bytecode caches aside) with its size and mtime."""
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


def new_source_files(before: dict[str, tuple[int, int]]) -> list[str]:
    """Files that appeared under ros2_ws/src since ``before`` (new .py files aside: others edit the tree)."""
    return sorted(p for p in files(SRC) if p not in before and not p.endswith(".py"))


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """``colcon build`` (plain install) of ros2_ws/src into a temporary folder, shared by this module."""
    if importlib.util.find_spec("colcon_core") is None or not (VENV / "bin" / "colcon").exists():
        pytest.fail(
            f"colcon is not installed in {VENV} (colcon-common-extensions is pinned in requirements/lock.txt): run scripts/setup"
        )
    root = tmp_path_factory.mktemp("colcon")
    source_before = files(SRC)
    env = colcon_env(root)
    places = ["--base-paths", str(SRC), "--build-base", str(root / "build"), "--install-base", str(root / "install")]
    cmake = ["--cmake-args", f"-DPython3_EXECUTABLE={VENV / 'bin' / 'python'}", "-DBUILD_TESTING=OFF"]
    build = subprocess.run(
        [str(VENV / "bin" / "colcon"), "build", *places, "--event-handlers", "console_cohesion+", *cmake],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT,
    )
    assert build.returncode == 0, f"colcon build failed:\n{build.stdout[-4000:]}\n{build.stderr[-2000:]}"
    assert not new_source_files(source_before), (
        f"colcon build wrote into the source tree: {new_source_files(source_before)}"
    )
    return {
        "root": root,
        "install": root / "install",
        "build": root / "build",
        "env": env,
        "places": places,
        "source_before": source_before,
    }


def sourced(workspace, cwd: Path, *command, env: dict[str, str] | None = None, timeout: float = 300):
    """``command`` run by bash in ``cwd`` after ``source install/setup.bash``, as a ROS user runs it."""
    return subprocess.run(
        ["bash", "-c", 'source "$0" && exec "$@"', str(workspace["install"] / "setup.bash"), *map(str, command)],
        cwd=cwd,
        env=env or workspace["env"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow
@pytest.mark.processes
def test_installed_cmas_runs_from_a_working_directory_of_its_own(workspace, domain_id, tmp_path):
    """From a plain install: the data is installed, imports resolve into the install space, ``cmas
    offline`` and ``cmas run`` with their defaults find the shipped scenario and gains through the
    ament index, and write only under the working directory."""
    install = workspace["install"]
    for package, folder in DATA:
        shipped = sorted(p.name for p in (SRC / package / folder).iterdir() if p.is_file())
        installed = sorted(p.name for p in (install / package / "share" / package / folder).iterdir())
        assert shipped and installed == shipped, f"{package}/{folder}: installed {installed}, shipped {shipped}"
    cmas = install / "cmas_tools" / "lib" / "cmas_tools" / "cmas"  # what `ros2 run cmas_tools cmas` runs
    assert cmas.is_file(), f"no {cmas}"
    install_before = files(install)
    env = {**workspace["env"], "ROS_DOMAIN_ID": str(domain_id)}

    where = sourced(
        workspace,
        tmp_path,
        VENV / "bin" / "python",
        "-c",
        "import cmas_common, cmas_leader, cmas_follower, cmas_sim, cmas_tools, cmas_msgs\n"
        "from cmas_common.resources import share_path\n"
        "for m in (cmas_common, cmas_leader, cmas_follower, cmas_sim, cmas_tools, cmas_msgs): print(m.__file__)\n"
        "print(share_path('cmas_tools', 'scenarios'))",
        env=env,
    )
    assert where.returncode == 0, where.stderr
    outside = [line for line in where.stdout.split() if not line.startswith(str(install))]
    assert not outside, f"after sourcing install/setup.bash these do not come from the install space: {outside}"

    offline = sourced(workspace, tmp_path, cmas, "offline", "--scenario", "paper", env=env)
    assert offline.returncode == 0, offline.stdout + offline.stderr
    assert "RMS x 0.0574 m, y 0.1287 m" in offline.stdout, offline.stdout

    args = ["run", "--duration", "2", "--speed", "0", "--no-viz", "--domain-id", str(domain_id)]
    run = sourced(workspace, tmp_path, cmas, *args, env=env)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    bags = sorted(tmp_path.glob("runs/*/bag"))
    assert len(bags) == 1, f"expected one bag under {tmp_path / 'runs'}: {bags}\n{run.stdout}"
    bag = bags[0]
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap")) and (bag / "metrics.json").is_file(), sorted(
        p.name for p in bag.iterdir()
    )
    params = (bag.parent / "params.yaml").read_text()
    gains = re.search(r"gains_file: (\S+)", params)
    assert gains and gains.group(1) == str(
        install / "cmas_leader" / "share" / "cmas_leader" / "gains" / "repaired.json"
    ), gains and gains.group(1)

    install_after = files(install)
    changed = sorted(
        p for p in install_after.keys() | install_before.keys() if install_after.get(p) != install_before.get(p)
    )
    assert not changed, f"cmas wrote into the install space: {changed}"
    assert not new_source_files(workspace["source_before"]), (
        f"cmas wrote into the source tree: {new_source_files(workspace['source_before'])}"
    )


@pytest.mark.slow
@pytest.mark.processes
def test_colcon_test_runs_the_follower_tests(workspace, domain_id):
    """``colcon test --packages-select cmas_follower`` runs tests/follower (not 0 tests) and they pass."""
    env = {**workspace["env"], "ROS_DOMAIN_ID": str(domain_id)}
    colcon = VENV / "bin" / "colcon"
    select = ["--packages-select", "cmas_follower", "--return-code-on-test-failure"]
    test = sourced(workspace, workspace["root"], colcon, "test", *workspace["places"], *select, env=env)
    assert test.returncode == 0, test.stdout[-4000:] + test.stderr[-2000:]
    results = ["--test-result-base", str(workspace["build"] / "cmas_follower"), "--verbose"]
    report = sourced(workspace, workspace["root"], colcon, "test-result", *results, env=env)
    summary = re.search(r"Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped", report.stdout)
    assert summary, report.stdout + report.stderr
    tests, errors, failures, _skipped = map(int, summary.groups())
    assert tests > 0 and errors == 0 and failures == 0, report.stdout
    assert (
        'classname="cmas_follower.test_consensus"' in (workspace["build"] / "cmas_follower" / "pytest.xml").read_text()
    )
