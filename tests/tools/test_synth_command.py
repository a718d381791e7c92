"""``cmas synth``: exit codes, the printed diagnosis and advice, ``--verify``'s answers, bad input.

What the command calls (synthesis, gain files, their verification) is tested by the leader's tests
(tests/leader/test_synthesis.py, tests/leader/test_gainfile.py).
"""

import json

import pytest
import yaml
from support import GAINS, SYNTHESIS_CONFIGS

from cmas_leader.gainfile import content_hash, load_gains
from cmas_tools.commands import synth as synth_cli

CONFIGS = SYNTHESIS_CONFIGS


def paper_config_data():
    return yaml.safe_load((CONFIGS / "paper.yaml").read_text())


def shipped_gains(name: str) -> dict:
    """The content of a shipped gain file, to edit."""
    return json.loads((GAINS / f"{name}.json").read_text())


def rewrite(tmp_path, data, rehash=True, name="g.json"):
    """Write ``data`` as a gain file; with ``rehash`` the hash is made to match (a forger's
    edit), otherwise the stored hash is kept (a careless edit)."""
    data = json.loads(json.dumps(data))
    if rehash:
        data["sha256"] = content_hash(data)
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


# --- paper: infeasible, with a diagnosis -----------------------------------------------------


def test_paper_cli_exits_2_writes_nothing_and_diagnoses(tmp_path, capsys):
    out = tmp_path / "paper.json"
    code = synth_cli.main(["--config", str(CONFIGS / "paper.yaml"), "--out", str(out)])
    text = capsys.readouterr()
    assert code == 2
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert "infeasible" in text.out
    assert "fails at 24 of 32 vertices: 0-9, 12-13, 16-25, 28-29" in text.out
    assert "16 vertices (0-7, 16-23; all with v_r = 0)" in text.out
    assert "repaired" in text.out
    assert "solving with CLARABEL" in text.err  # the progress line


def test_paper_cli_leaves_an_existing_file_alone(tmp_path):
    out = tmp_path / "old.json"
    out.write_text("previous")
    assert synth_cli.main(["--config", str(CONFIGS / "paper.yaml"), "--out", str(out)]) == 2
    assert out.read_text() == "previous"


# --- feasible: written, verified -------------------------------------------------------------


def test_a_feasible_config_writes_gains_that_verify(tmp_path, capsys):
    config, out = CONFIGS / "bounded.yaml", tmp_path / "bounded.json"
    assert synth_cli.main(["--config", str(config), "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert f"{out}: bounded gains for 32 vertices, CLARABEL" in text.out
    assert "solving with CLARABEL" in text.err
    assert load_gains(out).certified and [p.name for p in tmp_path.iterdir()] == ["bounded.json"]
    assert json.loads(out.read_text())["source"].startswith(f"cmas synth --config {config} --solver clarabel (")
    assert synth_cli.main(["--verify", str(out)]) == 0
    assert f"{out}: bounded certificate verified" in capsys.readouterr().out


def test_verify_exits_2_for_a_forged_or_an_uncertified_file(tmp_path, capsys):
    data = shipped_gains("repaired")
    data["F"][5][1][2] += 0.01
    forged = rewrite(tmp_path, data)  # a fresh hash: it loads, but its certificate does not hold
    assert synth_cli.main(["--verify", str(forged)]) == 2
    assert "does NOT verify" in capsys.readouterr().out
    assert synth_cli.main(["--verify", str(GAINS / "paper-appendix.json")]) == 2
    assert "NOT a certificate" in capsys.readouterr().out


def test_bounded_too_fast_is_infeasible_with_advice(tmp_path, capsys):
    data = yaml.safe_load((CONFIGS / "bounded.yaml").read_text())
    data["decay_rate"] = 2.0
    cfg_path = tmp_path / "fast.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    out = tmp_path / "fast.json"
    assert synth_cli.main(["--config", str(cfg_path), "--out", str(out)]) == 2
    assert not out.exists()
    text = capsys.readouterr().out
    assert "decay_rate 2 is too fast" in text and "largest feasible is about" in text


# --- bad input -------------------------------------------------------------------------------


def _edit(data, path, value):
    node = data
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()


@pytest.mark.parametrize(
    "path,value,field,words",
    [
        (("scheduling", "v_r"), [0.2, 0.1], "scheduling.v_r", "lower bound 0.2 must be < upper"),
        (("scheduling", "e_x"), [4.0, 4.0], "scheduling.e_x", "must be <"),
        (("G",), [[-700, 0], [0, -600]], "G", "expected shape (3, 2) (a list of 3 lists of 2 numbers)"),
        (
            ("G",),
            [[-700, 0, 1], [0, -600], [0, 0]],
            "G[0]",
            "expected shape (2,) (a list of 2 numbers), got a list of 3",
        ),
        (("formulation",), "optimal", "formulation", "expected one of paper, repaired, bounded"),
        (("solver",), "mosek", "solver", "expected one of clarabel, scs"),
        (("sigam",), 10.0, "sigam", "did you mean 'sigma'"),
        (("mu",), _DELETE, "mu", "missing"),
        (("mu",), "100", "mu", "expected a finite number, got '100'"),
        (("scheduling", "v_ref"), [0, 1], "scheduling.v_ref", "unknown scheduling variable"),
    ],
)
def test_bad_config_exits_1_naming_the_field(tmp_path, capsys, path, value, field, words):
    data = paper_config_data()
    _edit(data, path, value)
    cfg_path = tmp_path / "bad.yaml"
    cfg_path.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "g.json"
    assert synth_cli.main(["--config", str(cfg_path), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert f"{cfg_path}: {field}: " in err and words in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--config", "/nonexistent/cfg.yaml", "--out", "x.json"], "/nonexistent/cfg.yaml: file: not found"),
        (["--config", str(CONFIGS / "paper.yaml")], "--out GAINS is required"),
        (["--config", str(CONFIGS / "paper.yaml"), "--out", "x", "--solver", "cplex"], "invalid choice"),
        ([], "required"),
        (["--verify", "/nonexistent/g.json"], "/nonexistent/g.json: file: not found"),
    ],
)
def test_bad_command_lines_exit_1(capsys, argv, words):
    assert synth_cli.main(argv) == 1
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_invalid_yaml_names_the_line(tmp_path, capsys):
    cfg_path = tmp_path / "broken.yaml"
    cfg_path.write_text("formulation: paper\nscheduling: [1, 2\n")
    assert synth_cli.main(["--config", str(cfg_path), "--out", str(tmp_path / "g.json")]) == 1
    assert "not valid YAML" in capsys.readouterr().err


def test_not_json_and_tampered_file_cli_exit_1(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    assert synth_cli.main(["--verify", str(bad)]) == 1
    assert f"{bad}: line 1: not valid JSON" in capsys.readouterr().err
    data = shipped_gains("repaired")
    data["F"][0][0][0] = 1.0
    path = rewrite(tmp_path, data, rehash=False)
    assert synth_cli.main(["--verify", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"{path}: sha256: hash mismatch" in err and "Traceback" not in err


# --- families --------------------------------------------------------------------------------


def test_sweep_writes_a_family_of_certified_files(tmp_path, capsys):
    out = tmp_path / "family"
    argv = ["--config", str(CONFIGS / "bounded.yaml"), "--sweep", "feedback_bounds.scale=1,0.5", "--out", str(out)]
    assert synth_cli.main(argv) == 0
    family = json.loads((out / "family.json").read_text())
    assert [m["value"] for m in family["members"]] == [0.5, 1.0]
    rates = [m["certified_decay_rate"] for m in family["members"]]
    assert rates[0] <= rates[1]
    for m in family["members"]:
        assert synth_cli.main(["--verify", str(out / m["file"])]) == 0
    assert "certified decay rate" in capsys.readouterr().out


@pytest.mark.parametrize(
    "sweep,words",
    [
        ("decay_rate=1,2", "sweep feedback_bounds"),
        ("feedback_bounds.scale=1,x", "'x' is not a number"),
        ("feedback_bounds.scale=1,-2", "positive numbers"),
        ("feedback_bounds.scale", "expected KEY=V1,V2"),
    ],
)
def test_bad_sweeps_exit_1_before_solving(tmp_path, capsys, sweep, words):
    out = tmp_path / "family"
    argv = ["--config", str(CONFIGS / "bounded.yaml"), "--sweep", sweep, "--out", str(out)]
    assert synth_cli.main(argv) == 1
    assert words in capsys.readouterr().err
    assert not (out / "family.json").exists()


def test_maximize_rate_writes_the_largest_certified_rate(tmp_path, capsys):
    out = tmp_path / "fast.json"
    assert synth_cli.main(["--config", str(CONFIGS / "bounded.yaml"), "--maximize-rate", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["parameters"]["decay_rate"] > 0.2  # the config's 0.2 is where the search started
    assert any("maximized by bisection" in n for n in data["notes"])
    assert synth_cli.main(["--config", str(CONFIGS / "paper.yaml"), "--maximize-rate", "--out", str(out)]) == 1
