"""``cmas scenario generate`` and its core ``cmas_tools.generate``: every generated team loads,
reaches every follower, keeps its spacing and is reproducible; bad input writes nothing."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml
from support import REPO_ROOT, SCENARIOS

from cmas_follower.graph import CommunicationGraph
from cmas_tools import generate as gen
from cmas_tools.commands import scenario as scenario_command
from cmas_tools.scenario import Scenario, load_scenario

CMAS = REPO_ROOT / "scripts" / "cmas"
SIZES = (1, 5, 50, 200)


def run_generate(capsys, *args) -> tuple[int, str, str]:
    code = scenario_command.main(["generate", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def robot_points(scenario: Scenario) -> np.ndarray:
    return np.array([pose[:2] for pose in scenario.initial_poses], dtype=float)


def min_distance(points: np.ndarray) -> float:
    """Independent of the generator's own check: all pairs at once."""
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    gaps[np.diag_indices(len(points))] = np.inf
    return float(gaps.min())


def hears(scenario: Scenario) -> dict[str, set[str]]:
    """follower -> the robots it hears, the leader by its id."""
    return {
        f.id: set(f.neighbours) | ({scenario.leader.id} if f.leader_weight > 0 else set()) for f in scenario.followers
    }


@pytest.mark.parametrize("layout", gen.LAYOUTS)
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("graph", gen.GRAPHS)
def test_every_generated_team_loads_reaches_everyone_and_keeps_its_spacing(tmp_path, capsys, graph, n, layout):
    out = tmp_path / "team.yaml"
    code, stdout, stderr = run_generate(
        capsys, "--followers", n, "--graph", graph, "--layout", layout, "--seed", 7, "--out", out
    )
    assert code == 0 and stderr == "", stderr
    assert f"wrote {out}" in stdout
    scenario = load_scenario(out)
    assert [f.id for f in scenario.followers] == [f"follower_{k}" for k in range(1, n + 1)]
    graph_matrix = scenario.graph()
    assert graph_matrix.unreachable_followers() == []
    assert np.all(np.linalg.eigvals(graph_matrix.L_plus_M).real > 0), "L + M must be nonsingular (Section 5)"
    assert min_distance(robot_points(scenario)) >= 1.0 - 1e-9
    paper = load_scenario("paper")
    assert scenario.leader == paper.leader and scenario.reference == paper.reference
    assert {f.pose[2] for f in scenario.followers} == {paper.leader.pose[2]}, "headings: the leader's, as the paper's"
    text = out.read_text()
    assert f"#   cmas scenario generate --followers {n} --graph {graph} --layout {layout}" in text
    follower_lines = [line for line in text.splitlines() if line.startswith("  - {id: follower_")]
    assert len(follower_lines) == n, "one follower per line, in flow style"


def _expected_senders(graph: str) -> dict[str, set[str]]:
    f = {k: f"follower_{k}" for k in range(1, 8)}
    return {
        "chain": {f[1]: {"leader"}} | {f[k]: {f[k - 1]} for k in range(2, 8)},
        "star": {f[k]: {"leader"} for k in range(1, 8)},
        "tree": {f[1]: {"leader"}, f[2]: {"leader"}, f[3]: {f[1]}, f[4]: {f[1]}, f[5]: {f[2]}, f[6]: {f[2]}}
        | {f[7]: {f[3]}},
        "ring-with-leader": {f[1]: {"leader", f[7]}} | {f[k]: {f[k - 1]} for k in range(2, 8)},
    }[graph]


@pytest.mark.parametrize("graph", ["chain", "star", "tree", "ring-with-leader"])
def test_the_fixed_graphs_are_the_ones_described(tmp_path, capsys, graph):
    out = tmp_path / "seven.yaml"
    assert run_generate(capsys, "--followers", 7, "--graph", graph, "--out", out)[0] == 0
    assert hears(load_scenario(out)) == _expected_senders(graph)


def test_the_binary_tree_of_five_is_the_paper_s_fig_4(tmp_path, capsys):
    out = tmp_path / "five.yaml"
    assert run_generate(capsys, "--followers", 5, "--graph", "tree", "--out", out)[0] == 0
    fig4 = CommunicationGraph.paper_fig4()
    assert np.array_equal(load_scenario(out).graph().L_plus_M, fig4.L_plus_M)


def test_a_random_tree_hears_one_earlier_robot_each(tmp_path, capsys):
    out = tmp_path / "random.yaml"
    assert run_generate(capsys, "--followers", 200, "--graph", "random-tree", "--seed", 3, "--out", out)[0] == 0
    order = {"leader": 0} | {f"follower_{k}": k for k in range(1, 201)}
    heard = hears(load_scenario(out))
    for follower, senders in heard.items():
        assert len(senders) == 1, (follower, senders)
        assert order[next(iter(senders))] < order[follower]
    assert len({next(iter(s)) for s in heard.values()}) > 20, "200 draws: not one parent for all"


def test_k_nearest_hears_the_nearest_robots_nearer_the_leader(tmp_path, capsys):
    out = tmp_path / "near.yaml"
    assert run_generate(capsys, "--followers", 50, "--graph", "k-nearest", "--nearest", 3, "--out", out)[0] == 0
    scenario = load_scenario(out)
    points = dict(zip(scenario.robot_ids, robot_points(scenario)))
    rank = {r: (float(np.linalg.norm(p - points["leader"])), k) for k, (r, p) in enumerate(points.items())}

    def before(r: str, f: str) -> bool:  # r comes before f: nearer the leader (1 nm), or as near and listed first
        (dr, kr), (df, kf) = rank[r], rank[f]
        return dr < df - 1e-9 or (abs(dr - df) <= 1e-9 and kr < kf)

    for follower, senders in hears(scenario).items():
        earlier = {r for r in points if r != follower and before(r, follower)}
        assert senders <= earlier and len(senders) == min(3, len(earlier)), follower
        gap = {r: float(np.linalg.norm(points[r] - points[follower])) for r in earlier}
        farthest_heard = max(gap[s] for s in senders)
        assert all(gap[r] >= farthest_heard - 1e-9 for r in earlier - senders), f"{follower} skips a nearer robot"


def test_the_same_seed_writes_the_same_file_and_another_seed_another_tree(tmp_path, capsys, monkeypatch):
    texts = {}
    for folder, seed in (("a", 11), ("b", 11), ("c", 12)):
        (tmp_path / folder).mkdir()
        monkeypatch.chdir(tmp_path / folder)  # the same command line, --out relative
        args = ("--followers", 50, "--graph", "random-tree", "--weight", "0.5:1.5", "--seed", seed)
        assert run_generate(capsys, *args, "--out", "team.yaml")[0] == 0
        texts[folder] = (tmp_path / folder / "team.yaml").read_bytes()
    assert texts["a"] == texts["b"]
    assert hears(load_scenario(tmp_path / "a" / "team.yaml")) != hears(load_scenario(tmp_path / "c" / "team.yaml"))


def test_drawn_weights_lie_in_the_range_and_constant_weights_are_the_weight(tmp_path, capsys):
    drawn, fixed = tmp_path / "drawn.yaml", tmp_path / "fixed.yaml"
    assert (
        run_generate(capsys, "--followers", 50, "--graph", "k-nearest", "--weight", "0.2:0.4", "--out", drawn)[0] == 0
    )
    assert run_generate(capsys, "--followers", 50, "--graph", "tree", "--weight", "2.5", "--out", fixed)[0] == 0
    weights = [w for f in load_scenario(drawn).followers for w in [*f.neighbours.values(), f.leader_weight] if w]
    assert min(weights) >= 0.2 and max(weights) <= 0.4 and len(set(weights)) > 10
    fixed_weights = {w for f in load_scenario(fixed).followers for w in [*f.neighbours.values(), f.leader_weight] if w}
    assert fixed_weights == {2.5}


@pytest.mark.parametrize("layout", gen.LAYOUTS)
@pytest.mark.parametrize("spacing", [0.37, 2.0])
def test_any_spacing_is_held_to_the_nanometre(tmp_path, capsys, layout, spacing):
    out = tmp_path / "spaced.yaml"
    args = ("--followers", 200, "--graph", "star", "--layout", layout, "--spacing", spacing, "--out", out)
    assert run_generate(capsys, *args)[0] == 0
    distance = min_distance(robot_points(load_scenario(out)))
    assert distance >= spacing - 1e-9
    assert distance < spacing * 1.01, "no wasted room: the closest pair is about the spacing"


def test_the_base_scenario_gives_leader_reference_and_limits(tmp_path, capsys):
    out = tmp_path / "limited.yaml"
    assert run_generate(capsys, "--followers", 5, "--graph", "chain", "--base", "paper-limited", "--out", out)[0] == 0
    team, base = load_scenario(out), load_scenario("paper-limited")
    assert (team.v_max, team.omega_max) == (base.v_max, base.omega_max) and team.v_max is not None
    assert team.leader == base.leader and team.reference == base.reference and team.safety == base.safety
    assert team.name == "limited", "the name defaults to the file's stem"


def _keyed_comments(text: str) -> dict[str, str]:
    """``section.key`` (or ``key`` at the top) -> the comment of its line."""
    comments, section = {}, ""
    for line in text.splitlines():
        match = re.match(r"^(\s*)([A-Za-z_]+):(.*?)(?:\s#\s(.*))?$", line)
        if not match or line.lstrip().startswith("#"):
            continue
        indent, key, _, comment = match.groups()
        if not indent:
            section = key
        if comment:
            comments[f"{section}.{key}" if indent else key] = comment.strip()
    return comments


def test_the_file_is_commented_like_the_shipped_scenarios(tmp_path, capsys):
    out = tmp_path / "team.yaml"
    assert run_generate(capsys, "--followers", 5, "--graph", "star", "--out", out)[0] == 0
    text = out.read_text()
    ours, shipped = _keyed_comments(text), _keyed_comments((SCENARIOS / "paper.yaml").read_text())
    differ = {"duration", "leader.gains"}  # "one lap"; "a path relative to this file" (ours are absolute)
    assert len(shipped) > 20, "the comment reader found the shipped comments"
    assert {k: ours.get(k) for k in shipped if k not in differ} == {k: v for k, v in shipped.items() if k not in differ}
    assert set(differ) <= set(ours)
    header = text.split("\nname:")[0].splitlines()
    assert len(header) >= 5 and all(line.startswith("#") for line in header)
    assert "cmas scenario generate" in header[2] and "5 followers: star graph, grid layout" in header[0]


BAD: dict[str, tuple[list[object], str]] = {
    "no followers": (["--followers", 0, "--graph", "chain"], "--followers: expected an integer in 1..1000, got 0"),
    "followers not a number": (["--followers", "many", "--graph", "chain"], "--followers: invalid int value"),
    "an unknown graph": (["--followers", 5, "--graph", "mesh"], "--graph: invalid choice: 'mesh'"),
    "zero spacing": (["--followers", 5, "--graph", "chain", "--spacing", 0], "--spacing: expected a positive number"),
    "negative spacing": (["--followers", 5, "--graph", "chain", "--spacing", -1], "--spacing: expected a positive"),
    "a weight of zero": (["--followers", 5, "--graph", "chain", "--weight", 0], "--weight: expected 0 < low"),
    "a reversed weight range": (
        ["--followers", 5, "--graph", "chain", "--weight", "2:1"],
        "--weight: expected 0 < low",
    ),
    "a weight beyond the scenario's bound": (
        ["--followers", 5, "--graph", "chain", "--weight", "1:1e300"],
        "--weight: expected 0 < low <= high <= 1000, got 1.0:1e+300",
    ),
    "a spacing that leaves the world": (
        ["--followers", 50, "--graph", "chain", "--spacing", 1e6],
        "--spacing: the grid layout of 50 followers at 1e+06 m places a robot 4e+06 m from the world origin, "
        "beyond a scenario's 1e+06 m",
    ),
    "a negative seed": (["--followers", 5, "--graph", "random-tree", "--seed", -1], "--seed: expected an integer >= 0"),
    "nearest with a tree": (
        ["--followers", 5, "--graph", "tree", "--nearest", 2],
        "--nearest: only for --graph k-nearest",
    ),
    "nearest of zero": (
        ["--followers", 5, "--graph", "k-nearest", "--nearest", 0],
        "--nearest: expected an integer >= 1",
    ),
    "an unknown base": (["--followers", 5, "--graph", "chain", "--base", "nope"], "--base: 'nope' is neither a file"),
    "no graph": (["--followers", 5], "the following arguments are required: --graph"),
}


@pytest.mark.parametrize("case", list(BAD), ids=lambda c: c.replace(" ", "-"))
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, case):
    args, named = BAD[case]
    out = tmp_path / "team.yaml"
    code, stdout, stderr = run_generate(capsys, *args, "--out", out)
    assert code == 1
    assert len(stderr.splitlines()) == 1 and stderr.startswith("cmas scenario: error: "), stderr
    assert named in stderr, stderr
    assert list(tmp_path.iterdir()) == [], "nothing written, not even a temporary file"


def test_an_existing_out_is_refused_unless_forced(tmp_path, capsys):
    out = tmp_path / "team.yaml"
    out.write_text("mine\n")
    code, _, stderr = run_generate(capsys, "--followers", 5, "--graph", "chain", "--out", out)
    assert code == 1 and stderr == f"cmas scenario: error: --out: {out} exists (--force replaces it)\n"
    assert out.read_text() == "mine\n" and list(tmp_path.iterdir()) == [out]
    code, _, stderr = run_generate(capsys, "--followers", 5, "--graph", "chain", "--out", out, "--force")
    assert code == 0 and stderr == ""
    assert len(load_scenario(out).followers) == 5


def test_a_folder_as_out_is_refused(tmp_path, capsys):
    code, _, stderr = run_generate(capsys, "--followers", 5, "--graph", "chain", "--out", tmp_path, "--force")
    assert code == 1 and "is a folder" in stderr and list(tmp_path.iterdir()) == []


def test_a_verb_is_required(capsys):
    assert scenario_command.main([]) == 1
    assert capsys.readouterr().err.startswith("cmas scenario: error: the following arguments are required")


def test_the_core_alone(tmp_path):
    """The generator without the command line: a spec, a base, the checked text."""
    base = load_scenario("paper")
    spec = gen.TeamSpec(followers=12, graph="ring-with-leader", layout="circle", spacing=0.5, name="ring")
    team = gen.generate(spec, base, "test", tmp_path / "ring.yaml")
    assert yaml.safe_load(team.text) == team.data and team.scenario.name == "ring"
    assert team.min_distance >= 0.5 and not (tmp_path / "ring.yaml").exists(), "generate() writes nothing"
    with pytest.raises(gen.GenerateError) as bad:
        gen.team_scenario(gen.TeamSpec(followers=5, graph="chain", spacing=float("nan")), base)
    assert bad.value.field == "spacing"


@pytest.mark.parametrize("text", ["on", "OFF", "yes", "1e-9", "1_000", "0o17", "1:30", "null", "plain_name"])
def test_a_string_is_written_so_that_both_yaml_readings_give_it_back(text):
    """A plain string reads back as itself by yaml.safe_load (YAML 1.1) and by cmas's own reading
    (YAML 1.2's core schema); any other is quoted."""
    from cmas_common.fields import load_yaml

    written = gen.flow({"k": [text]})
    assert yaml.safe_load(written) == {"k": [text]} and load_yaml(written) == {"k": [text]}, written
    assert (text not in ("plain_name",)) == ('"' in written), written


def test_the_generator_imports_without_rclpy(tmp_path):
    code = (
        "import json, sys; import cmas_tools.generate, cmas_tools.commands.scenario; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'cvxpy'))))"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[-1]) == []


# A generated 50-follower team running complete, with nothing lost, in every layout:
# tests/tools/test_layouts.py (it runs one instead of this file running another).


def test_a_layout_closer_than_the_spacing_is_never_returned(tmp_path, monkeypatch):
    """The generator's own spacing check, seen working: a layout that breaks it is refused."""
    squeezed = gen.layout_positions
    monkeypatch.setattr(
        gen, "layout_positions", lambda layout, n, centre, spacing: squeezed(layout, n, centre, spacing / 2)
    )
    with pytest.raises(RuntimeError, match="below the spacing"):
        gen.generate(gen.TeamSpec(followers=5, graph="chain"), load_scenario("paper"), "test", tmp_path / "x.yaml")


def test_the_default_name_is_the_file_s_stem_made_plain(tmp_path, capsys):
    out = tmp_path / "my team (v2).yaml"
    assert run_generate(capsys, "--followers", 2, "--graph", "star", "--out", out)[0] == 0
    assert load_scenario(out).name == "my_team__v2_"


def test_a_formation_puts_each_follower_at_its_place_with_the_safety_filter(tmp_path, capsys):
    out = tmp_path / "wedge.yaml"
    code, stdout, _ = run_generate(
        capsys, "--followers", 4, "--graph", "tree", "--formation", "wedge", "--spacing", 0.4, "--base", "formation",
        "--out", out,
    )  # fmt: skip
    assert code == 0 and "a wedge formation" in stdout
    scenario = load_scenario(out)
    assert scenario.team.formation and scenario.team.safety is not None and scenario.team.safety.min_distance == 0.3
    leader = np.array(scenario.leader.pose[:2])
    for follower in scenario.followers:
        a_x, a_y = scenario.team.places[follower.id]
        assert np.allclose(np.array(follower.pose[:2]) - leader, [a_x, a_y], atol=1e-6)  # the leader heads along +x
    assert min_distance(robot_points(scenario)) >= 0.4 - 2e-6


def test_a_formation_the_limits_cannot_hold_is_refused_naming_the_place(tmp_path, capsys):
    out = tmp_path / "ring.yaml"
    code, _, stderr = run_generate(
        capsys, "--followers", 20, "--graph", "chain", "--formation", "circle", "--spacing", 0.6, "--base", "formation",
        "--out", out,
    )  # fmt: skip
    assert code == 1 and not out.exists()
    assert "--formation: circle at --spacing 0.6:" in stderr and "more than 0.9 v_max = 0.198 m/s" in stderr


def test_min_distance_turns_the_filter_on_over_a_base_with_limits(tmp_path, capsys):
    out = tmp_path / "safe.yaml"
    argv = ["--followers", 3, "--graph", "star", "--min-distance", 0.3, "--out", out]
    code, _, _ = run_generate(capsys, *argv, "--base", "paper-limited")
    assert code == 0 and load_scenario(out).team.safety.min_distance == 0.3
    code, _, stderr = run_generate(capsys, *argv, "--base", "paper", "--force")  # no limits: the filter needs them
    assert code == 1 and "give limits.v_max and limits.omega_max" in stderr
