"""The packages and what each may import (docs/architecture.md), checked on the source.

The import rules are read with ``ast`` from every ``.py`` file of each package (nothing is
imported): ``import``, ``from ... import`` (at module top or inside a function) and
``importlib.import_module("...")`` / ``__import__("...")`` with a literal name. Each checker is a
small function of a source tree, so the tests below also feed it synthetic trees and show that it
reports a violation. The tests of each package, under ``tests/<area>`` (``colcon test`` runs them
for that package alone), follow the same table plus the package's ``test_depend``s. What an import
pulls in at run time (``cvxpy`` for the leader node, ``rclpy`` for the ROS-free core) is checked in
a fresh interpreter.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest
from support import REPO_ROOT

SRC = REPO_ROOT / "ros2_ws" / "src"
TESTS = REPO_ROOT / "tests"

#: package -> the other cmas packages its source may import. Arrows point down only: the tools
#: stand on the roles, the roles (leader, follower, simulator) are peers on cmas_common.
ALLOWED: dict[str, frozenset[str]] = {
    "cmas_msgs": frozenset(),
    "tf2_msgs": frozenset(),  # the standard TFMessage, built from its definition
    "cmas_common": frozenset({"cmas_msgs"}),
    "cmas_leader": frozenset({"cmas_common", "cmas_msgs"}),
    "cmas_follower": frozenset({"cmas_common", "cmas_msgs"}),
    "cmas_sim": frozenset({"cmas_common", "cmas_msgs", "tf2_msgs"}),
    "cmas_tools": frozenset({"cmas_common", "cmas_msgs", "cmas_leader", "cmas_follower", "cmas_sim"}),
}

#: tests/<area> -> the package whose tests it holds (its setup.cfg's ``[tool:pytest] testpaths``).
#: They may import what the package may import, plus its package.xml ``test_depend``s.
TEST_AREAS: dict[str, str] = {
    "common": "cmas_common",
    "leader": "cmas_leader",
    "follower": "cmas_follower",
    "sim": "cmas_sim",
    "tools": "cmas_tools",
    "msgs": "cmas_msgs",
    "tf2_msgs": "tf2_msgs",
}

#: Folders of tests/ that belong to no package: they check the repository as a whole.
WORKSPACE_TESTS = {"workspace"}

#: Folders of a package that are not its installed source.
NOT_SOURCE = {"test", "tests", "build", "install", "log", "__pycache__"}

#: Modules that must import without rclpy (the functional core of each package).
ROS_FREE_CORE = [
    "cmas_tools.generate",
    "cmas_tools.analysis.run_status",
    "cmas_leader.scheduling_fit",
    "cmas_common.actuators",
    "cmas_common.atomic",
    "cmas_common.angles",
    "cmas_common.decisions",
    "cmas_common.wire",
    "cmas_common.delay_line",
    "cmas_common.impairments",
    "cmas_common.fates",
    "cmas_leader.qlpv",
    "cmas_leader.tracking",
    "cmas_leader.convex_law",
    "cmas_leader.kanayama",
    "cmas_leader.trajectories",
    "cmas_leader.gainfile",
    "cmas_follower.consensus",
    "cmas_follower.graph",
    "cmas_follower.delay_margin",
    "cmas_follower.topology",
    "cmas_follower.formation",
    "cmas_follower.leader_observer",
    "cmas_common.safety",
    "cmas_common.safety_layer",
    "cmas_common.planar_qp",
    "cmas_common.scan",
    "cmas_follower.leader_tracking",
    "cmas_follower.follower_core",
    "cmas_sim.sensing",
    "cmas_tools.scenario_team",
    "cmas_tools.analysis.team_formation",
    "cmas_common.parameters",
    "cmas_common.agent_parameters",
    "cmas_leader.leader_parameters",
    "cmas_follower.follower_parameters",
    "cmas_sim.sim_parameters",
    "cmas_tools.analysis.team_series",
    "cmas_tools.analysis.formation_offline",
    "cmas_sim.kinematics",
    "cmas_sim.rates",
    "cmas_tools.analysis.metrics",
    "cmas_tools.analysis.offline",
    "cmas_tools.analysis.team_offline",
    "cmas_tools.analysis.tuning",
    "cmas_tools.analysis.front",
    "cmas_tools.sweep",
]

SOLVERS = ["cvxpy", "clarabel", "scs"]


# -- the checkers -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Import:
    """One import of a cmas module: which package's file imports what, and where."""

    package: str
    module: str
    path: Path
    line: int

    @property
    def target(self) -> str:
        return self.module.split(".")[0]


def imported_modules(source: str, filename: str = "<source>") -> list[tuple[str, int]]:
    """(absolute module name, line) of every import in ``source``: ``import``, ``from ... import``
    (relative ones are skipped: they stay in their package) and ``import_module("...")`` /
    ``__import__("...")`` calls with a literal name, wherever they stand."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module, node.lineno))
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
            args = list(node.args[:1]) + [k.value for k in node.keywords if k.arg == "name"]
            if name in ("import_module", "__import__") and args:
                arg = args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and not arg.value.startswith("."):
                    found.append((arg.value, node.lineno))
    return found


def packages(src: Path) -> dict[str, Path]:
    """Package name (from its package.xml) -> its folder, for every package under ``src``."""
    found = {}
    for manifest in sorted(src.glob("*/package.xml")):
        found[ET.parse(manifest).getroot().findtext("name", "").strip()] = manifest.parent
    return found


def source_files(package_dir: Path) -> list[Path]:
    """Every ``.py`` file of a package except its tests and build artefacts."""
    return [p for p in sorted(package_dir.rglob("*.py")) if not NOT_SOURCE & set(p.relative_to(package_dir).parts[:-1])]


def cmas_imports_in(package: str, files: list[Path]) -> list[Import]:
    """Every import of a ``cmas_*`` module in ``files``, made on behalf of ``package``."""
    found = []
    for path in files:
        for module, line in imported_modules(path.read_text(), str(path)):
            if module.split(".")[0].startswith("cmas_"):
                found.append(Import(package, module, path, line))
    return found


def cmas_imports(src: Path) -> list[Import]:
    """Every import of a ``cmas_*`` module in the source of every package under ``src``."""
    return [imp for package, folder in packages(src).items() for imp in cmas_imports_in(package, source_files(folder))]


def import_violations(src: Path, allowed: dict[str, frozenset[str]] = ALLOWED) -> list[str]:
    """One line per import that ``allowed`` does not permit (a package may import itself)."""
    return [
        f"{imp.path.relative_to(src)}:{imp.line}: {imp.package} imports {imp.module} "
        f"(it may import: {', '.join(sorted(allowed.get(imp.package, ()))) or 'no cmas package'})"
        for imp in cmas_imports(src)
        if imp.target != imp.package and imp.target not in allowed.get(imp.package, frozenset())
    ]


def declared(manifest: Path, tags: tuple[str, ...]) -> set[str]:
    """The dependencies a package.xml declares under ``tags``."""
    root = ET.parse(manifest).getroot()
    return {(e.text or "").strip() for tag in tags for e in root.iter(tag)}


def exec_depends(manifest: Path) -> set[str]:
    """The run-time dependencies a package.xml declares (``exec_depend`` and ``depend``)."""
    return declared(manifest, ("exec_depend", "depend"))


def area_files(area_dir: Path) -> list[Path]:
    """Every ``.py`` file under a tests/<area> folder (tests and their helpers)."""
    return [p for p in sorted(area_dir.rglob("*.py")) if "__pycache__" not in p.parts]


def area_import_violations(
    tests: Path, src: Path, allowed: dict[str, frozenset[str]] = ALLOWED, areas: dict[str, str] = TEST_AREAS
) -> list[str]:
    """One line per import, in a file under ``tests/<area>``, that the area's package may not
    make: what ``allowed`` permits it, itself, and the cmas packages its package.xml lists as
    ``test_depend`` (or ``depend``). An area that is neither in ``areas`` nor a workspace folder is
    reported too: its tests would belong to no package."""
    manifests = packages(src)
    problems = [
        f"{folder.name}/: a test folder of no package (add it to TEST_AREAS or WORKSPACE_TESTS)"
        for folder in sorted(tests.iterdir())
        if folder.is_dir() and folder.name not in areas and folder.name not in WORKSPACE_TESTS and area_files(folder)
    ]
    for area, package in areas.items():
        if not (tests / area).is_dir():
            continue
        test_depends = declared(manifests[package] / "package.xml", ("test_depend", "depend")) & set(allowed)
        may = allowed.get(package, frozenset()) | test_depends
        problems += [
            f"{imp.path.relative_to(tests)}:{imp.line}: the tests of {package} import {imp.module} "
            f"(they may import: {', '.join(sorted(may | {package}))})"
            for imp in cmas_imports_in(package, area_files(tests / area))
            if imp.target != package and imp.target not in may
        ]
    return problems


def manifest_violations(src: Path, allowed: dict[str, frozenset[str]] = ALLOWED) -> list[str]:
    """One line per cmas package a package imports but its package.xml does not declare, and per
    declared cmas package it may not import."""
    imported: dict[str, set[str]] = {}
    for imp in cmas_imports(src):
        if imp.target != imp.package:
            imported.setdefault(imp.package, set()).add(imp.target)
    problems = []
    for package, folder in packages(src).items():
        declared = exec_depends(folder / "package.xml")
        for missing in sorted(imported.get(package, set()) - declared):
            problems.append(f"{package}/package.xml: {package} imports {missing} but has no <exec_depend>{missing}")
        for forbidden in sorted({d for d in declared if d in allowed} - allowed.get(package, frozenset()) - {package}):
            problems.append(f"{package}/package.xml: declares {forbidden}, which {package} may not import")
    return problems


def modules_brought_in(modules: list[str], watched: list[str], cwd: Path) -> dict:
    """Import ``modules`` one after the other in a fresh interpreter started in ``cwd`` (first on
    its ``sys.path``); for each, the ``watched`` modules that first appeared in ``sys.modules``
    with it."""
    code = textwrap.dedent("""
        import importlib, json, sys
        modules, watched = json.loads(sys.argv[1]), json.loads(sys.argv[2])
        seen, brought = set(), {}
        for module in modules:
            importlib.import_module(module)
            new = {w for w in watched if w in sys.modules} - seen
            brought[module] = sorted(new)
            seen |= new
        print(json.dumps(brought))
    """)
    result = subprocess.run(
        [sys.executable, "-c", code, json.dumps(modules), json.dumps(watched)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


# -- synthetic trees --------------------------------------------------------------------------
def fake_package(
    src: Path, name: str, depends: list[str], files: dict[str, str], test_depends: tuple[str, ...] = ()
) -> None:
    """A package folder under ``src``: a package.xml declaring ``depends`` (and ``test_depends``)
    and source ``files``."""
    folder = src / name
    (folder / name).mkdir(parents=True)
    deps = "".join(f"<exec_depend>{d}</exec_depend>" for d in depends)
    deps += "".join(f"<test_depend>{d}</test_depend>" for d in test_depends)
    (folder / "package.xml").write_text(f'<?xml version="1.0"?><package format="3"><name>{name}</name>{deps}</package>')
    (folder / name / "__init__.py").write_text("")
    for relative, text in files.items():
        path = folder / name / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def fake_tests(tests: Path, files: dict[str, str]) -> None:
    """Test files under a synthetic ``tests`` folder: relative path -> source."""
    for relative, text in files.items():
        path = tests / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))


def copy_real_tree(target: Path) -> tuple[Path, Path]:
    """The package.xml and source files of every package, and every test file, copied under
    ``target``: (its src, its tests)."""
    src, tests = target / "src", target / "tests"
    for folder in packages(SRC).values():
        for path in [folder / "package.xml", *source_files(folder)]:
            (src / folder.name / path.relative_to(folder)).parent.mkdir(parents=True, exist_ok=True)
            (src / folder.name / path.relative_to(folder)).write_text(path.read_text())
    for path in area_files(TESTS):
        (tests / path.relative_to(TESTS)).parent.mkdir(parents=True, exist_ok=True)
        (tests / path.relative_to(TESTS)).write_text(path.read_text())
    return src, tests


# -- the real tree ----------------------------------------------------------------------------
def test_the_table_names_every_package():
    assert set(packages(SRC)) == set(ALLOWED), "add a new package to ALLOWED (and to docs/architecture.md)"


def test_imports_respect_the_table():
    assert cmas_imports(SRC), "the checker found no cmas import at all: it is reading the wrong tree"
    assert import_violations(SRC) == []


def test_package_xml_declares_what_is_imported():
    assert manifest_violations(SRC) == []


def test_the_test_areas_name_every_package():
    assert set(TEST_AREAS.values()) == set(packages(SRC)), "add the new package's tests/<area> to TEST_AREAS"


def test_each_package_s_tests_import_what_the_package_may_import():
    """tests/<area> is what ``colcon test`` runs for its package: it may use that package, what the
    package may import and its package.xml test_depends (tests/follower: cmas_sim), nothing else."""
    imports = [imp for area, pkg in TEST_AREAS.items() for imp in cmas_imports_in(pkg, area_files(TESTS / area))]
    assert {imp.package for imp in imports} >= set(TEST_AREAS.values()) - {"cmas_msgs", "tf2_msgs"}, (
        "the checker read no tests"
    )
    assert area_import_violations(TESTS, SRC) == []


def test_importing_the_leader_node_loads_no_solver(tmp_path):
    brought = modules_brought_in(["cmas_leader.leader_node"], SOLVERS + ["rclpy"], tmp_path)
    assert brought["cmas_leader.leader_node"] == ["rclpy"], brought  # rclpy: proof the import ran


def test_loading_the_shipped_gains_loads_no_solver(tmp_path):
    """What the leader node does at start: build the convex law from a certified gain file."""
    code = textwrap.dedent("""
        import json, sys
        from cmas_common.resources import share_path
        from cmas_leader.controllers import make_controller
        make_controller("convex", str(share_path("cmas_leader", "gains", "repaired.json")))
        print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in json.loads(sys.argv[1]))))
    """)
    result = subprocess.run(
        [sys.executable, "-c", code, json.dumps(SOLVERS)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[-1]) == []


def test_the_core_imports_without_rclpy(tmp_path):
    brought = modules_brought_in(ROS_FREE_CORE, ["rclpy"], tmp_path)
    assert {m: w for m, w in brought.items() if w} == {}


def test_the_field_module_imports_without_rclpy(tmp_path):
    if not (SRC / "cmas_common" / "cmas_common" / "fields.py").exists():
        pytest.skip("cmas_common.fields does not exist yet")
    assert modules_brought_in(["cmas_common.fields"], ["rclpy"], tmp_path) == {"cmas_common.fields": []}


# -- the checkers see violations --------------------------------------------------------------
FORBIDDEN = [
    ("cmas_follower", "cmas_leader"),
    ("cmas_sim", "cmas_leader"),
    ("cmas_follower", "cmas_sim"),
    ("cmas_sim", "cmas_follower"),
    ("cmas_leader", "cmas_tools"),
    ("cmas_leader", "cmas_sim"),
    ("cmas_common", "cmas_leader"),
    ("cmas_common", "cmas_follower"),
    ("cmas_common", "cmas_sim"),
    ("cmas_common", "cmas_tools"),
]


@pytest.mark.parametrize(("importer", "imported"), FORBIDDEN, ids=[f"{a}->{b}" for a, b in FORBIDDEN])
def test_a_forbidden_import_is_reported(tmp_path, importer, imported):
    fake_package(tmp_path, importer, ["cmas_common", "cmas_msgs"], {"node.py": f"from {imported}.core import thing\n"})
    (problem,) = import_violations(tmp_path)
    assert f"{importer}/node.py:1: {importer} imports {imported}.core" in problem


def test_every_form_of_import_is_seen(tmp_path):
    fake_package(
        tmp_path,
        "cmas_sim",
        ["cmas_common"],
        {
            "a.py": "import cmas_leader\n",
            "b.py": "import os, cmas_leader.qlpv as q\n",
            "c.py": "from cmas_leader.tracking import ReferenceSample\n",
            "d.py": """
            def late():
                from cmas_leader import gainfile
                return gainfile
        """,
            "e.py": """
            import importlib
            LAW = importlib.import_module("cmas_leader.convex_law")
        """,
            "f.py": """
            from importlib import import_module
            def load():
                return import_module(name="cmas_leader.kanayama"), __import__("cmas_leader.trajectories")
        """,
            "g.py": """
            from typing import TYPE_CHECKING
            if TYPE_CHECKING:
                from cmas_leader.leader_node import LeaderNode
        """,
            "sub/h.py": "class X:\n    def m(self):\n        import cmas_leader.controllers\n",
        },
    )
    reported = {(line.split(":")[0], line.split(" imports ")[1].split(" ")[0]) for line in import_violations(tmp_path)}
    assert reported == {
        ("cmas_sim/cmas_sim/a.py", "cmas_leader"),
        ("cmas_sim/cmas_sim/b.py", "cmas_leader.qlpv"),
        ("cmas_sim/cmas_sim/c.py", "cmas_leader.tracking"),
        ("cmas_sim/cmas_sim/d.py", "cmas_leader"),
        ("cmas_sim/cmas_sim/e.py", "cmas_leader.convex_law"),
        ("cmas_sim/cmas_sim/f.py", "cmas_leader.kanayama"),
        ("cmas_sim/cmas_sim/f.py", "cmas_leader.trajectories"),
        ("cmas_sim/cmas_sim/g.py", "cmas_leader.leader_node"),
        ("cmas_sim/cmas_sim/sub/h.py", "cmas_leader.controllers"),
    }


def test_what_is_allowed_is_not_reported(tmp_path):
    fake_package(
        tmp_path,
        "cmas_tools",
        [],
        {
            "cli.py": "import cmas_leader, cmas_follower.graph, cmas_sim.rates, cmas_common.atomic\nfrom . import usage\n",
        },
    )
    fake_package(
        tmp_path,
        "cmas_sim",
        [],
        {
            "node.py": "from cmas_common.qos import DATA_QOS\nfrom cmas_msgs.msg import AgentState\nfrom .rates import x\n"
            'import cmas_sim.kinematics\nNAME = "cmas_leader"  # a string, not an import\n',
        },
    )
    fake_package(tmp_path, "cmas_leader", [], {})
    (tmp_path / "cmas_leader" / "test").mkdir()
    (tmp_path / "cmas_leader" / "test" / "test_x.py").write_text("import cmas_tools\n")  # a test, not the source
    assert import_violations(tmp_path) == []


def test_an_undeclared_or_forbidden_dependency_is_reported(tmp_path):
    fake_package(tmp_path, "cmas_follower", ["cmas_msgs", "cmas_leader"], {"node.py": "import cmas_common.qos\n"})
    fake_package(tmp_path, "cmas_tools", ["cmas_common", "cmas_sim"], {"cli.py": "import cmas_common, cmas_sim\n"})
    assert manifest_violations(tmp_path) == [
        "cmas_follower/package.xml: cmas_follower imports cmas_common but has no <exec_depend>cmas_common",
        "cmas_follower/package.xml: declares cmas_leader, which cmas_follower may not import",
    ]


def test_a_test_importing_beyond_its_package_is_reported(tmp_path):
    src, tests = tmp_path / "src", tmp_path / "tests"
    fake_package(src, "cmas_common", ["cmas_msgs"], {})
    fake_package(src, "cmas_leader", ["cmas_common"], {})
    fake_package(src, "cmas_follower", ["cmas_common"], {}, test_depends=("python3-pytest", "cmas_sim"))
    fake_package(src, "cmas_tools", ["cmas_leader"], {})
    fake_tests(
        tests,
        {
            "leader/test_synth.py": "from cmas_leader.synthesis import synthesize\nfrom cmas_tools.commands import synth\n",
            "leader/helpers.py": "import cmas_common.fields, conftest\n\ndef late():\n    import cmas_follower\n",
            "common/test_faults.py": """
            import importlib
            from cmas_msgs.msg import AgentState
            NODE = importlib.import_module("cmas_leader.leader_node")
        """,
            "follower/test_team.py": "import cmas_sim.kinematics\nfrom cmas_follower import graph\nimport cmas_tools\n",
            "tools/test_all.py": "import cmas_leader, cmas_follower, cmas_sim, cmas_common, cmas_msgs\n",
            "workspace/test_anything.py": "import cmas_tools, cmas_leader\n",
            "stray/test_x.py": "import cmas_common\n",
            "conftest.py": "import cmas_common.resources\n",  # shared by all, in no area
        },
    )
    assert area_import_violations(tests, src) == [
        "stray/: a test folder of no package (add it to TEST_AREAS or WORKSPACE_TESTS)",
        "common/test_faults.py:4: the tests of cmas_common import cmas_leader.leader_node "
        "(they may import: cmas_common, cmas_msgs)",
        "leader/helpers.py:4: the tests of cmas_leader import cmas_follower "
        "(they may import: cmas_common, cmas_leader, cmas_msgs)",
        "leader/test_synth.py:2: the tests of cmas_leader import cmas_tools.commands "
        "(they may import: cmas_common, cmas_leader, cmas_msgs)",
        "follower/test_team.py:3: the tests of cmas_follower import cmas_tools "
        "(they may import: cmas_common, cmas_follower, cmas_msgs, cmas_sim)",
    ]


def test_a_cli_import_added_to_a_copy_of_the_real_tests_is_reported(tmp_path):
    """The real tests, copied with the real packages, pass; one import of the cmas synth command in
    the leader's synthesis tests fails."""
    src, tests = copy_real_tree(tmp_path)
    assert area_import_violations(tests, src) == []
    test_file = tests / "leader" / "test_synthesis.py"
    lines = len(test_file.read_text().splitlines())
    test_file.write_text(test_file.read_text() + "\n\ndef test_cli():\n    from cmas_tools.commands import synth\n")
    assert area_import_violations(tests, src) == [
        f"leader/test_synthesis.py:{lines + 4}: the tests of cmas_leader import cmas_tools.commands "
        "(they may import: cmas_common, cmas_leader, cmas_msgs)"
    ]


def test_the_import_probe_sees_what_a_module_pulls_in(tmp_path):
    (tmp_path / "needs_ros.py").write_text("import rclpy\n")
    (tmp_path / "needs_a_solver.py").write_text("import clarabel\n")
    (tmp_path / "plain.py").write_text("import json\n")
    brought = modules_brought_in(["plain", "needs_ros", "needs_a_solver"], SOLVERS + ["rclpy"], tmp_path)
    assert brought == {"plain": [], "needs_ros": ["rclpy"], "needs_a_solver": ["clarabel"]}


def test_a_late_import_added_to_a_copy_of_the_real_tree_is_reported(tmp_path):
    """The real sources, copied, pass; one late import of the leader in the simulator node fails."""
    src, _ = copy_real_tree(tmp_path)
    assert import_violations(src) == [] and manifest_violations(src) == []
    sim_node = src / "cmas_sim" / "cmas_sim" / "sim_node.py"
    lines = len(sim_node.read_text().splitlines())
    sim_node.write_text(sim_node.read_text() + "\n\ndef _late():\n    import cmas_leader.qlpv\n")
    assert import_violations(src) == [
        f"cmas_sim/cmas_sim/sim_node.py:{lines + 4}: cmas_sim imports cmas_leader.qlpv (it may import: cmas_common, cmas_msgs, tf2_msgs)"
    ]
    assert manifest_violations(src) == [
        "cmas_sim/package.xml: cmas_sim imports cmas_leader but has no <exec_depend>cmas_leader"
    ]
