"""Theorem 1 and the bounded design: the LMI formulas, the three formulations, the CLI."""

import json

import numpy as np
import pytest
import yaml

from cmas_leader.gainfile import load_gains, verify
from cmas_leader.qlpv import PAPER_SPACE, input_matrix, state_matrix, vertex_matrices
from cmas_leader.synthesis import (
    Certified,
    ConfigError,
    Infeasible,
    affine_maps,
    config_from_mapping,
    diagnose_theorem1,
    load_config,
    synthesize,
    theorem1_blocks,
    theorem1_unknowns,
)
from cmas_tools.commands import synth as synth_cli
from conftest import SYNTHESIS_CONFIGS

CONFIGS = SYNTHESIS_CONFIGS
RNG = np.random.default_rng(3)


def paper_config_data():
    return yaml.safe_load((CONFIGS / "paper.yaml").read_text())


def random_certificate(l):
    unknowns = theorem1_unknowns(l)
    return unknowns.unpack(RNG.standard_normal(unknowns.size))


# --- the formula of Psi_i -------------------------------------------------------------------


def test_psi_matches_the_printed_blocks():
    cfg = load_config(CONFIGS / "paper.yaml")
    p = cfg.parameters
    A, B = vertex_matrices(cfg.space, "full")
    c = random_certificate(32)
    psi = theorem1_blocks(A, B, p, c)["Psi"]
    G, mu, phi, sigma = p.G, p.mu, p.phi, p.sigma
    N, O, K, I, X = c["N"], c["O"], c["K"], c["I"], c["X"]
    for i in (0, 13, 31):
        Ai, Bi, Si, Pi = A[i], B[i], c["S"][i], c["P"][i]
        p11 = phi * X + G @ Si + Si.T @ G.T - (N @ Ai + Ai.T @ N.T)
        p21 = N.T + Pi - O @ Ai + sigma * G @ Si
        p31 = -Bi.T @ N.T - K @ Ai + I.T @ G.T + mu * Si
        p32 = sigma * I.T @ G.T + K - Bi.T @ O.T
        p33 = mu * (I + I.T) - K @ Bi - Bi.T @ K.T
        printed = np.block([[p11, p21.T, p31.T], [p21, O + O.T, p32.T], [p31, p32, p33]])
        np.testing.assert_allclose(psi[i], printed, rtol=1e-12, atol=1e-9)


def test_psi_is_the_quadratic_form_of_the_proof():
    """z^T Psi_i z equals dV/dt plus both multiplier terms of (27), with rho at vertex i."""
    cfg = load_config(CONFIGS / "paper.yaml")
    p = cfg.parameters
    A, B = vertex_matrices(cfg.space, "full")
    c = random_certificate(32)
    psi = theorem1_blocks(A, B, p, c)["Psi"]
    i = 21
    F = np.linalg.solve(c["I"], c["S"][i])
    e, de, u = RNG.standard_normal(3), RNG.standard_normal(3), RNG.standard_normal(2)
    z = np.concatenate([e, de, u])
    lyapunov = 2 * e @ c["P"][i] @ de + p.phi * e @ c["X"] @ e
    first = 2 * (e @ c["N"] + de @ c["O"] + u @ c["K"]) @ (de - A[i] @ e - B[i] @ u)
    second = 2 * (e @ p.G + p.sigma * de @ p.G + p.mu * u) @ c["I"] @ (u + F @ e)
    assert z @ psi[i] @ z == pytest.approx(lyapunov + first + second, rel=1e-9)


def test_affine_map_reproduces_the_formula():
    cfg = load_config(CONFIGS / "paper.yaml")
    A, B = vertex_matrices(cfg.space, "full")
    unknowns = theorem1_unknowns(32)
    lmis = lambda c: theorem1_blocks(A, B, cfg.parameters, c)  # noqa: E731
    maps = affine_maps(unknowns, lmis)
    z = RNG.standard_normal(unknowns.size)
    direct = lmis(unknowns.unpack(z))
    for name, (C, c0, shape) in maps.items():
        np.testing.assert_allclose((C @ z + c0).reshape(shape), direct[name], rtol=1e-12, atol=1e-8)


# --- paper: infeasible, with a diagnosis -----------------------------------------------------


def test_paper_data_violates_the_necessary_conditions():
    cfg = load_config(CONFIGS / "paper.yaml")
    d = diagnose_theorem1(cfg.space, "full", cfg.parameters)
    v_r_zero = [i for i in range(32) if cfg.space.vertices()[i, 1] == 0.0]
    assert sorted({i for i, _ in d.structural}) == v_r_zero and len(v_r_zero) == 16
    assert {k for _, k in d.structural} == {2}  # the e_s state
    assert len(d.failing_vertices) == 24
    assert set(v_r_zero) <= set(d.failing_vertices)
    extra = sorted(set(d.failing_vertices) - set(v_r_zero))
    assert all(cfg.space.vertices()[i, 3] == -6.5 for i in extra)  # e_x at its lower bound
    assert d.proves_infeasible


def test_repaired_data_passes_the_necessary_conditions():
    cfg = load_config(CONFIGS / "repaired.yaml")
    d = diagnose_theorem1(cfg.space, "small_error", cfg.parameters)
    assert not d.structural and not d.failing_vertices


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


# --- repaired and bounded: feasible, verified -----------------------------------------------


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """repaired and bounded gain files synthesized once for this module."""
    d = tmp_path_factory.mktemp("gains")
    paths = {}
    for name in ("repaired", "bounded"):
        paths[name] = d / f"{name}.json"
        assert synth_cli.main(["--config", str(CONFIGS / f"{name}.yaml"), "--out", str(paths[name])]) == 0
    return paths


@pytest.mark.parametrize("name", ["repaired", "bounded"])
def test_feasible_formulations_write_files_that_verify(shipped, name, capsys):
    report = verify(shipped[name])
    assert report.certified and report.passed
    assert synth_cli.main(["--verify", str(shipped[name])]) == 0
    assert "certificate verified" in capsys.readouterr().out
    data = json.loads(shipped[name].read_text())
    assert data["formulation"] == name and data["certified"] is True
    assert np.array(data["F"]).shape == (32, 2, 3)
    assert data["solver"]["name"] == "CLARABEL"


def test_repaired_certificate_margins(shipped):
    data = json.loads(shipped["repaired"].read_text())
    checks = {c["name"]: c for c in data["verification"]["checks"]}
    psi = checks["Psi_i (24), largest eigenvalue"]
    assert len(psi["values"]) == 32 and max(psi["values"]) < 0
    assert min(checks["P_i, smallest eigenvalue"]["values"]) > 0
    assert set(data["certificate"]) == {"N", "O", "K", "I", "X", "S", "P"}


def _frozen_rates(gains, zeta, model):
    space = gains.space
    rho, _ = space.memberships(zeta)
    F = np.einsum("ni,ijk->njk", rho, gains.F)
    A = state_matrix(space, zeta)
    B = input_matrix(space, zeta, model)
    return np.linalg.eigvals(A - B @ F).real.max(axis=1)


@pytest.mark.parametrize("name,rate", [("repaired", 0.0), ("bounded", 0.2)])
def test_blended_frozen_loops_are_stable_in_the_box(shipped, name, rate):
    """The certificate covers every frozen zeta in the box: the blended loop is Hurwitz."""
    gains = load_gains(shipped[name])
    space = gains.space
    zeta = space.lower + (space.upper - space.lower) * RNG.random((300, space.p))
    assert (_frozen_rates(gains, zeta, "small_error") < -rate).all()


def test_bounded_gains_respect_their_input_bounds(shipped):
    data = json.loads(shipped["bounded"].read_text())
    gains = load_gains(shipped["bounded"])
    Q = np.array(data["certificate"]["Q"])
    # extreme points of the ellipsoid along random directions, at random zeta in the box
    d = RNG.standard_normal((200, 3))
    e = d @ np.linalg.cholesky(Q).T
    e /= np.sqrt(np.einsum("na,ab,nb->n", e, np.linalg.inv(Q), e))[:, None]
    space = gains.space
    zeta = space.lower + (space.upper - space.lower) * RNG.random((200, space.p))
    rho, _ = space.memberships(zeta)
    u = -np.einsum("ni,ijk,nk->nj", rho, gains.F, e)
    assert (np.abs(u) <= np.array([0.2, 2.6]) + 1e-12).all()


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


def test_scs_on_the_small_bounded_problem():
    """SCS is selectable; whatever it returns is re-checked by numpy."""
    cfg = config_from_mapping(dict(yaml.safe_load((CONFIGS / "bounded.yaml").read_text()), solver="scs"))
    outcome = synthesize(cfg)
    assert outcome.solver.name == "SCS"
    if isinstance(outcome, Certified):
        assert outcome.verification.passed
    else:
        assert isinstance(outcome, Infeasible)
        assert outcome.verification is None or not outcome.verification.passed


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


def test_bad_config_raises_config_error():
    data = paper_config_data()
    data["phi"] = -1
    with pytest.raises(ConfigError, match="phi"):
        config_from_mapping(data, "x.yaml")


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


def test_paper_space_is_the_default_box():
    cfg = load_config(CONFIGS / "paper.yaml")
    np.testing.assert_array_equal(cfg.space.bounds, PAPER_SPACE.bounds)
    assert cfg.space.names == PAPER_SPACE.names
