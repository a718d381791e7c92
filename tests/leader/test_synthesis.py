"""Theorem 1 and the bounded design: the LMI formulas, the three formulations, config errors.

The ``cmas synth`` command (exit codes, printed diagnosis, ``--verify``) is tested in
tests/tools/test_synth_command.py."""

import json

import numpy as np
import pytest
import yaml
from support import SYNTHESIS_CONFIGS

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
from synthesized_gains import synthesized_gainfile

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


# --- repaired and bounded: feasible, verified -----------------------------------------------


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """repaired and bounded gain files synthesized from the shipped configs (once per session)."""
    return {name: synthesized_gainfile(name, tmp_path_factory) for name in ("repaired", "bounded")}


@pytest.mark.parametrize("name", ["repaired", "bounded"])
def test_feasible_formulations_write_files_that_verify(shipped, name):
    report = verify(shipped[name])
    assert report.certified and report.passed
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


def test_bad_config_raises_config_error():
    data = paper_config_data()
    data["phi"] = -1
    with pytest.raises(ConfigError, match="phi"):
        config_from_mapping(data, "x.yaml")


def test_paper_space_is_the_default_box():
    cfg = load_config(CONFIGS / "paper.yaml")
    np.testing.assert_array_equal(cfg.space.bounds, PAPER_SPACE.bounds)
    assert cfg.space.names == PAPER_SPACE.names
