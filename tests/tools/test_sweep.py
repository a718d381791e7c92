"""Sweep specs, their points and the sweep folder (cmas_tools.sweep), and `cmas sweep` end to end."""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path

import pytest
from support import REPO_ROOT, SCENARIOS, next_domain_id

from cmas_tools.sweep import (
    Point,
    SweepError,
    load_sweep,
    read_results,
    set_field,
    table_rows,
    write_result,
    write_table,
)


def spec_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    return path


GRID = """\
scenario: paper
duration: 2
parameters:
  noise.position_std: [0.0, 0.01]
  followers[0].leader_weight: {from: 0.5, to: 1.5, num: 3}
"""


def test_a_grid_is_every_combination_with_stable_ids(tmp_path):
    spec = load_sweep(spec_file(tmp_path, GRID))
    assert len(spec.points) == 6 and spec.design == "grid"
    assert [p.values for p in spec.points[:3]] == [
        {"noise.position_std": 0.0, "followers[0].leader_weight": 0.5},
        {"noise.position_std": 0.0, "followers[0].leader_weight": 1.0},
        {"noise.position_std": 0.0, "followers[0].leader_weight": 1.5},
    ]
    assert len({p.id for p in spec.points}) == 6
    assert [p.id for p in load_sweep(spec.path).points] == [p.id for p in spec.points], "ids are stable"
    scenario = spec.scenario(spec.points[4])
    assert scenario.noise["position_std"] == 0.01 and scenario.followers[0].leader_weight == 1.0
    assert scenario.followers[1].leader_weight == 1.0, "only the named follower changes"


def test_a_random_design_is_reproducible_from_its_seed(tmp_path):
    text = "scenario: paper\ndesign: random\nsamples: 5\nseed: 3\nparameters:\n  noise.position_std: {from: 0.0, to: 0.1}\n"
    first = load_sweep(spec_file(tmp_path, text))
    again = load_sweep(first.path)
    values = [p.values["noise.position_std"] for p in first.points]
    assert values == [p.values["noise.position_std"] for p in again.points]
    assert len(set(values)) == 5 and all(0.0 <= v <= 0.1 for v in values)
    other = load_sweep(spec_file(tmp_path, text.replace("seed: 3", "seed: 4")))
    assert [p.values["noise.position_std"] for p in other.points] != values


@pytest.mark.parametrize(
    "text,message",
    [
        ("scenario: paper\nparameters: {}\n", "parameters: expected at least one field to sweep"),
        ("scenario: paper\nparameters:\n  noise..std: [1]\n", "parameters.noise..std: expected a field path"),
        ("scenario: paper\nparameters:\n  noise.position_std: 3\n", "expected a list of values or {from, to, num}"),
        ("scenario: paper\nparameters:\n  noise.position_std: [-1.0]\n", "point 0 (noise.position_std=-1.0)"),
        ("scenario: paper\nparameters:\n  noise.colour: [1]\n", "noise.colour: unknown key"),
        ("scenario: paper\nparameters:\n  followers[9].speed: [1]\n", "parameters.followers[9].speed: no such field"),
        (
            "scenario: nowhere\nparameters:\n  duration: [1]\n",
            "scenario: 'nowhere' is neither a file nor a shipped scenario",
        ),
        ("scenario: paper\nsamples: 3\nparameters:\n  duration: [1]\n", "samples: only for design: random"),
        ("scenario: paper\ndesign: random\nparameters:\n  duration: [1]\n", "samples: missing"),
        ("scenario: paper\nparameters:\n  duration: [1]\nseeds: 3\n", "seeds: unknown key"),
    ],
)
def test_a_bad_spec_is_a_clear_error(tmp_path, text, message):
    with pytest.raises(SweepError) as caught:
        load_sweep(spec_file(tmp_path, text))
    assert message in str(caught.value) and "sweep.yaml" in str(caught.value)


def test_set_field_walks_mappings_and_list_items():
    data = {"a": {"b": [{"c": 1}, {"c": 2}]}}
    set_field(data, "a.b[1].c", 5)
    set_field(data, "x.y", 3)
    assert data == {"a": {"b": [{"c": 1}, {"c": 5}]}, "x": {"y": 3}}
    with pytest.raises(IndexError):
        set_field(data, "a.b[7].c", 1)


def test_results_are_kept_per_point_and_only_a_matching_one_counts(tmp_path):
    spec = load_sweep(spec_file(tmp_path, GRID))
    out = tmp_path / "out"
    write_result(out, spec.points[0], "offline", {"rms_x": 0.1})
    write_result(out, spec.points[1], "offline", {"rms_x": 0.2})
    stale = Point(2, spec.points[2].id, {"noise.position_std": 9.0})  # another spec's values under this id
    write_result(out, stale, "offline", {"rms_x": 0.3})
    (out / "points" / "offline" / f"{spec.points[3].id}.json").write_text("{half")  # a torn file
    found = read_results(out, spec.points)
    assert sorted(found) == sorted([spec.points[0].id, spec.points[1].id])
    rows = table_rows(spec, list(found.values()))
    table = write_table(out, rows)
    with open(table) as stream:
        read = list(csv.DictReader(stream))
    assert [r["point"] for r in read] == ["0", "1"] and read[1]["rms_x"] == "0.2"
    assert read[0]["noise.position_std"] == "0.0" and read[0]["path"] == "offline"
    assert json.loads((out / "points" / "offline" / f"{spec.points[0].id}.json").read_text())["index"] == 0


def test_the_shipped_scenarios_can_be_swept(tmp_path):
    spec = load_sweep(
        spec_file(tmp_path, f"scenario: {SCENARIOS / 'paper-limited.yaml'}\nparameters:\n  duration: [1, 2]\n")
    )
    assert [spec.scenario(p).name for p in spec.points] == ["paper-limited"] * 2


# -- cmas sweep, end to end ---------------------------------------------------------------------
SMALL = """\
scenario: paper
duration: 2
parameters:
  noise.position_std: [0.0, 0.005]
  followers[0].leader_weight: [1.0, 2.0]
"""


def cmas_sweep(spec: Path, out: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(REPO_ROOT / "scripts" / "cmas"), "sweep", str(spec), "--out", str(out), "--progress", "off", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )


def table(out: Path) -> list[dict]:
    with open(out / "results.csv") as stream:
        return list(csv.DictReader(stream))


@pytest.mark.processes
def test_a_sweep_runs_on_a_local_dask_cluster_resumes_and_confirms_a_point_on_the_ros_path(tmp_path):
    from cmas_tools.analysis.team_offline import simulate_team_batch, team_figures
    from cmas_tools.commands.sweep import flat_figures

    spec_path = spec_file(tmp_path, SMALL)
    out = tmp_path / "out"
    first = cmas_sweep(spec_path, out, "--workers", "2")
    assert first.returncode == 0, first.stdout + first.stderr
    assert "4 points (grid over noise.position_std, followers[0].leader_weight); 0 kept, 4 to compute" in first.stdout
    rows = table(out)
    assert [(r["point"], r["path"]) for r in rows] == [(str(k), "offline") for k in range(4)]
    spec = load_sweep(spec_path)
    alone = flat_figures(team_figures(simulate_team_batch([spec.scenario(spec.points[3])], [2.0])[0]))
    assert float(rows[3]["leader.rms_x"]) == alone["leader.rms_x"], "a point of the sweep is that scenario's run"
    assert float(rows[3]["consensus.max_abs_final_speed_error"]) == alone["consensus.max_abs_final_speed_error"]
    figures = sorted(p.stem for p in (out / "figures").iterdir())
    assert "leader.rms_x" in figures and "consensus.max_abs_final_speed_error" in figures, figures

    (out / "points" / "offline" / f"{spec.points[2].id}.json").unlink()  # as if the sweep was killed there
    again = cmas_sweep(spec_path, out, "--workers", "1", "--ros", "2", "--domain-id", str(next_domain_id()))
    assert again.returncode == 0, again.stdout + again.stderr
    assert "3 kept, 1 to compute (resumed)" in again.stdout
    resumed = table(out)
    offline = [r for r in resumed if r["path"] == "offline"]
    assert offline == rows, "the recomputed point is what it was, the kept ones untouched"
    ros = [r for r in resumed if r["path"] == "ros"]
    assert [r["point"] for r in ros] == ["2"]
    assert (ros[0]["leader.rms_x"], ros[0]["leader.rms_y"]) == (rows[2]["leader.rms_x"], rows[2]["leader.rms_y"]), (
        "the ROS path's leader is the team offline's, bit for bit"
    )


def test_a_resumed_sweep_computes_a_failed_point_again_and_keeps_the_others(tmp_path, monkeypatch, capsys):
    """A point whose simulation fails is kept with its error (its row says it, the sweep exits 2);
    running the sweep again recomputes that point alone and leaves the others' files as they were.
    The cluster is replaced by the same evaluate_chunk called in this process."""
    from cmas_tools.commands import sweep as cmas_sweep_module

    spec_path = spec_file(tmp_path, SMALL.replace("duration: 2", "duration: 0.2"))
    out = tmp_path / "out"
    computed: list[list[int]] = []
    real_batch = cmas_sweep_module.simulate_team_batch
    broken = {"on": True}

    def flaky_batch(scenarios, durations):  # point 1 (position_std 0, leader_weight 2) fails the first time
        if broken["on"] and any(
            s.raw["noise"]["position_std"] == 0.0 and s.raw["followers"][0]["leader_weight"] == 2.0 for s in scenarios
        ):
            raise ValueError("injected failure")
        return real_batch(scenarios, durations)

    def in_process(spec, folder, todo, args):
        computed.append([p.index for p in todo])
        for index, figures in cmas_sweep_module.evaluate_chunk(spec, todo):
            cmas_sweep_module.write_result(folder, spec.points[index], "offline", figures)

    monkeypatch.setattr(cmas_sweep_module, "simulate_team_batch", flaky_batch)
    monkeypatch.setattr(cmas_sweep_module, "run_offline", in_process)
    argv = [str(spec_path), "--out", str(out), "--progress", "off"]

    assert cmas_sweep_module.command(argv) == 2
    first = capsys.readouterr()
    assert "4 points" in first.out and "0 kept, 4 to compute" in first.out
    assert "sweep: point 1 (offline) failed: ValueError: injected failure" in first.err
    rows = table(out)
    assert [r["point"] for r in rows] == ["0", "1", "2", "3"]
    assert rows[1]["error"] == "ValueError: injected failure" and not any(r.get("error") for r in rows[:1] + rows[2:])
    spec = load_sweep(spec_path)
    kept_files = {p.id: result_file(out, p).read_bytes() for p in spec.points if p.index != 1}

    broken["on"] = False
    assert cmas_sweep_module.command(argv) == 0
    again = capsys.readouterr()
    assert "3 kept, 1 to compute (resumed)" in again.out and "failed" not in again.err
    assert computed == [[0, 1, 2, 3], [1]], "only the failed point is computed again"
    resumed = table(out)
    assert not any(r.get("error") for r in resumed)
    assert [r for i, r in enumerate(resumed) if i != 1] == [
        {k: v for k, v in r.items() if k != "error"} for i, r in enumerate(rows) if i != 1
    ], "the kept points' rows are as they were"
    assert {p.id: result_file(out, p).read_bytes() for p in spec.points if p.index != 1} == kept_files
    assert read_results(out, spec.points).keys() == {p.id for p in spec.points}
    (alone,) = cmas_sweep_module.evaluate_chunk(spec, [spec.points[1]])
    assert float(resumed[1]["leader.rms_x"]) == alone[1]["leader.rms_x"]


def result_file(out: Path, point: Point) -> Path:
    return out / "points" / "offline" / f"{point.id}.json"


def test_a_folder_of_another_sweep_is_refused(tmp_path):
    out = tmp_path / "out"
    first = spec_file(tmp_path, SMALL)
    from cmas_tools.commands.sweep import sweep_folder
    from cmas_tools.usage import UsageError

    assert sweep_folder(out, load_sweep(first)) is False and sweep_folder(out, load_sweep(first)) is True
    other = tmp_path / "other.yaml"
    other.write_text(SMALL.replace("duration: 2", "duration: 3"))
    with pytest.raises(UsageError, match="holds another sweep"):
        sweep_folder(out, load_sweep(other))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(UsageError, match="not an empty folder or a sweep"):
        sweep_folder(tmp_path / "full", load_sweep(first))


def test_an_existing_dask_scheduler_is_used_by_its_address(tmp_path):
    from dask.distributed import LocalCluster

    spec_path = spec_file(tmp_path, SMALL.replace("[1.0, 2.0]", "[1.0]"))
    with LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        result = cmas_sweep(spec_path, tmp_path / "out", "--scheduler", cluster.scheduler_address)
        assert result.returncode == 0, result.stdout + result.stderr
        assert len(cluster.scheduler.task_prefixes) >= 1, "the tasks ran on the given cluster"
    assert len(table(tmp_path / "out")) == 2


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path):
    result = cmas_sweep(
        spec_file(tmp_path, SMALL), tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "2"
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    assert "cmas sweep: error: cannot start or reach --scheduler tcp://127.0.0.1:9" in result.stderr


def test_a_base_scenario_that_is_not_yaml_is_a_clear_error(tmp_path):
    (tmp_path / "broken.yaml").write_text("name: [unclosed\n")
    with pytest.raises(SweepError, match=r"broken\.yaml: line 2: not valid YAML"):
        load_sweep(spec_file(tmp_path, "scenario: broken.yaml\nparameters:\n  duration: [1]\n"))
