"""``cmas compare``: each controller through the ROS system, one table (Markdown, JSON) and an overlay."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from support import SCENARIOS, assert_one_clear_error, cmas, next_domain_id

PAPER = SCENARIOS / "paper.yaml"


@pytest.fixture(scope="module")
def comparison(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("compare") / "cmp"
    result = cmas(
        "compare",
        "--scenario",
        PAPER,
        "--duration",
        3,
        "--controllers",
        "repaired",
        "kanayama",
        "--out",
        out,
        "--domain-id",
        next_domain_id(),
        timeout=600,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result


@pytest.mark.ros
@pytest.mark.processes
def test_compare_tabulates_each_controller_from_its_bag(comparison):
    from cmas_tools.analysis.run_metrics import run_metrics

    out, result = comparison
    data = json.loads((out / "compare.json").read_text())
    assert data["controllers"] == ["repaired", "kanayama"] and set(data["runs"]) == {"repaired", "kanayama"}
    assert data["duration"] == 3.0 and data["paper"] == {"rms_x": 0.0145, "rms_y": 0.0261}
    for name, run in data["runs"].items():
        assert "--speed 0" in run["command"] and "--out" in run["command"]
        fresh = run_metrics(Path(run["bag"]))
        assert run["metrics"]["leader"]["rms_x"] == fresh["leader"]["rms_x"], "the table's figures are the bag's"
        assert run["metrics"]["leader"]["controller"] == ("kanayama" if name == "kanayama" else "convex")
    repaired, kanayama = (data["runs"][n]["metrics"]["leader"] for n in ("repaired", "kanayama"))
    assert repaired["rms_x"] != kanayama["rms_x"], "two different controllers, two different runs"
    assert (
        "--gains" in data["runs"]["repaired"]["command"]
        and "gains/repaired.json" in data["runs"]["repaired"]["command"]
    )

    table = (out / "compare.md").read_text()
    for row in ("| repaired |", "| kanayama |", "| paper (Section 6) | 0.0145 | 0.0261 |"):
        assert row in table, row
    assert f"{repaired['rms_x']:.4f}" in table
    assert "compare_overlay.png" in table
    overlay = out / "compare_overlay.png"
    assert overlay.read_bytes()[:4] == b"\x89PNG" and overlay.stat().st_size > 20_000
    assert "paper (Section 6)" in result.stdout, "the table is printed too"


def test_compare_refuses_bad_input_before_running(tmp_path, capsys):
    """Through ``main`` in this process; ``scripts/cmas compare``'s own refusal is the first case."""
    assert_one_clear_error(cmas("compare", "--controllers", "pid", "--out", tmp_path / "a"), "compare", "pid")
    assert not (tmp_path / "a").exists()
    run = lambda *argv: _compare_in_process(capsys, *argv)  # noqa: E731
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("keep")
    assert_one_clear_error(run("--out", tmp_path / "full"), "compare", "not an empty folder")
    assert_one_clear_error(run("--duration", "-1", "--out", tmp_path / "b"), "compare", "--duration")
    assert_one_clear_error(run("--scenario", tmp_path / "none.yaml", "--out", tmp_path / "c"), "compare", "none.yaml")


# --- the RMS-effort front (offline) ------------------------------------------------------------


def test_front_marks_non_dominated_designs_and_says_who_holds_the_front(tmp_path):
    from cmas_tools.commands import compare as compare_cli

    out = tmp_path / "front"
    argv = ["--front", "--scenario", str(PAPER), "--duration", "1", "--start", "behind", "--out", str(out)]
    assert compare_cli.main(argv) == 0
    data = json.loads((out / "front.json").read_text())
    assert set(data["fronts"]) == {"behind_unlimited", "behind_burger"}
    for key, front in data["fronts"].items():
        points = front["points"]
        families = {p["family"] for p in points}
        assert {"kanayama", "convex bounded", "convex repaired"} <= families
        # the marks are Pareto's definition, recomputed here
        obj = [(p["rms"], p["peak_v"], p["peak_omega"], p["energy"]) for p in points]
        for p, mine in zip(points, obj):
            dominated = any(all(o <= m for o, m in zip(other, mine)) and other != mine for other in obj)
            finite = all(v == v and abs(v) != float("inf") for v in mine)
            assert p["non_dominated"] == (finite and not dominated), (key, p["name"])
        if key.endswith("burger"):
            assert max(p["peak_v"] for p in points) <= 0.22 + 1e-12
            assert max(p["peak_omega"] for p in points) <= 2.84 + 1e-12
        assert front["summary"][0].startswith("against peak |v|: ") and "non-dominated" in front["summary"][-1]
        png = out / front["figure"]
        assert png.read_bytes()[:4] == b"\x89PNG"
    md = (out / "front.md").read_text()
    assert "## start behind" in md and "best design within" in md


def _compare_in_process(capsys, *argv) -> subprocess.CompletedProcess:
    """``cmas compare ARGV`` through its ``main`` (the CLI's error path, without a 3 s start-up)."""
    from cmas_tools.commands import compare as compare_cli

    code = compare_cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(list(argv), code, captured.out, captured.err)


def test_front_refuses_a_bad_start(tmp_path, capsys):
    run = lambda *argv: _compare_in_process(capsys, *argv)  # noqa: E731
    assert_one_clear_error(run("--front", "--start", "1,2", "--out", tmp_path / "f"), "compare", "--start")
    assert_one_clear_error(run("--start", "behind", "--out", tmp_path / "g"), "compare", "--start")
    assert_one_clear_error(run("--front", "--report", "--out", tmp_path / "h"), "compare", "--front")
    missing = run("--front", "--scenario", "no-such-scenario", "--out", tmp_path / "m")
    assert_one_clear_error(missing, "compare", "--scenario")
    assert not (tmp_path / "f").exists() and not (tmp_path / "m").exists()


@pytest.mark.parametrize("start", ["nan,0,0", "inf,0,0", "a,b,c", "1,2,3,4", "", "Behind"])
def test_front_refuses_every_malformed_start_before_writing(tmp_path, start):
    from cmas_tools.commands import compare as compare_cli
    from cmas_tools.scenario import load_scenario
    from cmas_tools.usage import UsageError

    with pytest.raises(UsageError, match="--start: expected scenario, behind, heading-off or X,Y,PHI"):
        compare_cli.start_pose(start, load_scenario("paper"))


def test_front_takes_a_negative_start_and_names_each_pose_apart():
    from cmas_tools.commands import compare as compare_cli

    args = compare_cli.parse_args(["--front", "--start", "-1,0,0", "--start", "behind"])
    assert args.start == ["-1,0,0", "behind"]
    # "1.5,2,0" and "1,5.2,0" were both front_1_5_2_0_*.png, the second overwriting the first
    assert compare_cli._pose_slug((1.5, 2.0, 0.0)) != compare_cli._pose_slug((1.0, 5.2, 0.0))


def test_a_diverged_design_is_never_marked_non_dominated():
    from cmas_tools.analysis.front import non_dominated

    assert non_dominated([(1.0, 1.0, 1.0, 1.0), (float("nan"), 0.1, 0.1, 0.1), (0.5, 2.0, 1.0, 1.0)]) == [
        True,
        False,
        True,
    ]
