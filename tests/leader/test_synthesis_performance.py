"""Performance in the synthesis: the decay-rate option (bisection), the effort bounds, families.

The checks here are written out from the formulas (the printed Psi_i of Theorem 1, the Theta
blocks of the bounded design, the Lyapunov equation of a frozen vertex loop), not through the
library's own block functions, so they check the certificates independently. The repaired cases
run on the 8 vertices of (omega_r, v_r, e_c), the small-error model's own variables (the 32-vertex
box adds only copies), to keep the solves short: about 1 s each."""

import numpy as np
import pytest
import scipy.linalg
import yaml
from support import SYNTHESIS_CONFIGS

from cmas_leader.gainfile import gainfile_data, load_gainfile, verify, write_gainfile
from cmas_leader.qlpv import vertex_matrices
from cmas_leader.synthesis import (
    Certified,
    ConfigError,
    certified_rate_of,
    config_from_mapping,
    initial_error_corners,
    load_config,
    maximize_decay_rate,
    synthesize_family,
    verify_certificate,
    with_parameter,
)


def small_repaired(name="repaired-effort.yaml", **changes):
    """A repaired config on the 8 vertices of (omega_r, v_r, e_c), with ``changes`` applied."""
    data = yaml.safe_load((SYNTHESIS_CONFIGS / name).read_text())
    data["scheduling"] = {k: v for k, v in data["scheduling"].items() if k in ("omega_r", "v_r", "e_c")}
    data.update(changes)
    return config_from_mapping(data, f"{name} (8 vertices)")


def printed_psi(A, B, p, c, alpha, effort):
    """Psi_i of eqs. (25)-(26) as printed, plus 2 alpha P_i in the (1,1) block and the identity
    in the (3,3) block for the guaranteed cost."""
    G, mu, phi, sigma = p.G, p.mu, p.phi, p.sigma
    N, O, K, I, X = c["N"], c["O"], c["K"], c["I"], c["X"]  # noqa: E741 (the paper's names)
    out = []
    for Ai, Bi, Si, Pi in zip(A, B, c["S"], c["P"]):
        p11 = phi * X + G @ Si + Si.T @ G.T - (N @ Ai + Ai.T @ N.T) + 2 * alpha * Pi
        p21 = N.T + Pi - O @ Ai + sigma * G @ Si
        p31 = -Bi.T @ N.T - K @ Ai + I.T @ G.T + mu * Si
        p32 = sigma * I.T @ G.T + K - Bi.T @ O.T
        p33 = mu * (I + I.T) - K @ Bi - Bi.T @ K.T + (np.eye(2) if effort else 0)
        out.append(np.block([[p11, p21.T, p31.T], [p21, O + O.T, p32.T], [p31, p32, p33]]))
    return np.array(out)


def largest_eig(blocks):
    return np.linalg.eigvalsh(0.5 * (blocks + np.swapaxes(blocks, -1, -2)))[:, -1]


def test_a_repaired_decay_rate_design_certifies_the_rate_it_claims():
    cfg = small_repaired("repaired.yaml", maximize="decay_rate")
    out = maximize_decay_rate(cfg)
    assert isinstance(out, Certified), getattr(out, "render", lambda: out)()
    rate = certified_rate_of(out)
    assert rate is not None and rate >= cfg.parameters.decay_rate
    assert rate >= out.config.parameters.decay_rate > 0  # the rate asked of the last solve, met
    A, B = vertex_matrices(cfg.space, "small_error")
    c = dict(out.certificate, S=out.certificate["I"] @ out.F)  # the certificate of the gains used
    assert largest_eig(printed_psi(A, B, cfg.parameters, c, 0.999 * rate, False)).max() < 0
    assert largest_eig(printed_psi(A, B, cfg.parameters, c, 1.01 * rate, False)).max() > 0  # the claim is tight
    assert any("maximized by bisection" in n for n in out.verification.notes)


def test_a_bounded_decay_rate_design_certifies_the_rate_it_claims():
    cfg = load_config(SYNTHESIS_CONFIGS / "bounded.yaml")
    out = maximize_decay_rate(cfg)
    assert isinstance(out, Certified)
    rate = certified_rate_of(out)
    assert rate > cfg.parameters.decay_rate  # the shipped 0.2 is not the largest
    A, B = vertex_matrices(cfg.space.subspace(("omega_r", "v_r", "e_c"))[0], "small_error")
    Q = out.certificate["Q"]
    first = [0, 1, 2, 3, 4, 5, 6, 7]
    F = out.F[[int(np.flatnonzero(cfg.space.subspace(("omega_r", "v_r", "e_c"))[1] == k)[0]) for k in first]]

    def worst(alpha):
        theta = [
            [Ak @ Q + Q @ Ak.T - Bk @ Fj @ Q - Q @ Fj.T @ Bk.T + 2 * alpha * Q for Fj in F] for Ak, Bk in zip(A, B)
        ]
        blocks = [theta[k][k] for k in range(8)] + [
            theta[k][j] + theta[j][k] for k in range(8) for j in range(k + 1, 8)
        ]
        return largest_eig(np.array(blocks)).max()

    assert worst(0.999 * rate) < 0 < worst(1.01 * rate)


def test_a_family_never_certifies_a_lower_rate_for_more_effort():
    cfg = load_config(SYNTHESIS_CONFIGS / "bounded.yaml")
    family = synthesize_family(cfg, "feedback_bounds.scale", [2.0, 0.5, 1.0])
    assert [v for v, _ in family] == [0.5, 1.0, 2.0]
    rates = []
    for value, out in family:
        assert isinstance(out, Certified)
        again = verify_certificate(
            out.config.formulation, out.config.space, out.config.parameters, out.F, out.certificate
        )
        assert again.passed
        assert np.allclose(out.config.parameters.feedback_bounds, value * cfg.parameters.feedback_bounds)
        rates.append(certified_rate_of(out))
    assert rates == sorted(rates) and rates[-1] > 1.3 * rates[0]


def test_a_repaired_family_along_the_energy_bound_is_monotone_too():
    cfg = small_repaired(maximize="decay_rate")
    family = synthesize_family(cfg, "effort.energy", [3000.0, 1000.0])
    assert all(isinstance(out, Certified) for _, out in family)
    (low, lo_out), (high, hi_out) = family
    assert (low, high) == (1000.0, 3000.0)
    assert hi_out.config.parameters.effort.energy == 3000.0
    assert certified_rate_of(lo_out) <= certified_rate_of(hi_out)


@pytest.fixture(scope="module")
def repaired_rate_design():
    """The small repaired config with its decay rate maximized, and its design (the tests only read it)."""
    cfg = small_repaired(maximize="decay_rate")
    return cfg, maximize_decay_rate(cfg)


def test_the_repaired_effort_bound_holds_on_every_frozen_vertex_loop(tmp_path, repaired_rate_design):
    cfg, out = repaired_rate_design
    energy = cfg.parameters.effort.energy
    assert isinstance(out, Certified)
    A, B = vertex_matrices(cfg.space, "small_error")
    corners = initial_error_corners(cfg.parameters.effort.initial_error)
    worst = 0.0
    for Ai, Bi, Fi in zip(A, B, out.F):
        closed = Ai - Bi @ Fi
        # integral of |F e|^2 along e' = closed e from e0 is e0^T W e0, closed^T W + W closed = -F^T F
        W = scipy.linalg.solve_continuous_lyapunov(closed.T, -Fi.T @ Fi)
        worst = max(worst, max(c @ W @ c for c in corners))
    assert 0 < worst <= energy
    path = tmp_path / "g.json"
    write_gainfile(path, gainfile_data(out, "test"))
    gf = load_gainfile(path)
    assert gf.parameters.effort.energy == energy and gf.parameters.decay_rate == out.config.parameters.decay_rate
    assert verify(gf).passed


def test_a_gain_file_with_an_edited_rate_or_energy_does_not_verify(tmp_path, repaired_rate_design):
    cfg, out = repaired_rate_design
    assert isinstance(out, Certified)
    data = gainfile_data(out, "test")
    rate = certified_rate_of(out)
    level = max(
        c @ P @ c for P in out.certificate["P"] for c in initial_error_corners(cfg.parameters.effort.initial_error)
    )
    # just past what the certificate proves: 1 % more rate, or an energy bound 1 % below V(0)'s bound
    for key, value in (("decay_rate", 1.01 * rate), ("effort", 0.99 * level)):
        edited = dict(data, parameters=dict(data["parameters"]))
        if key == "effort":
            edited["parameters"]["effort"] = dict(edited["parameters"]["effort"], energy=value)
        else:
            edited["parameters"][key] = value
        path = tmp_path / f"{key}.json"
        write_gainfile(path, edited)
        assert not verify(path).passed, key
    # and the claims it does prove still verify: 0.99 of the rate, 1.01 of the level
    edited = dict(data, parameters=dict(data["parameters"], decay_rate=0.99 * rate))
    edited["parameters"]["effort"] = dict(edited["parameters"]["effort"], energy=1.01 * level)
    write_gainfile(tmp_path / "true.json", edited)
    assert verify(tmp_path / "true.json").passed


@pytest.mark.parametrize(
    "changes,words",
    [
        ({"maximize": "energy"}, "expected one of decay_rate"),
        ({"decay_rate": -1.0}, "expected a number >= 0"),
        ({"effort": {"energy": 10.0}}, "effort.initial_error: missing"),
    ],
)
def test_bad_performance_options_name_the_field(changes, words):
    with pytest.raises(ConfigError, match=words):
        small_repaired(**changes)


def test_sweeping_a_parameter_that_is_no_effort_bound_is_refused():
    cfg = load_config(SYNTHESIS_CONFIGS / "bounded.yaml")
    with pytest.raises(ValueError, match="sweep feedback_bounds"):
        with_parameter(cfg, "decay_rate", 1.0)
    with pytest.raises(ValueError, match="no effort section"):
        with_parameter(load_config(SYNTHESIS_CONFIGS / "repaired.yaml"), "effort.energy", 1.0)


def test_a_member_keeps_the_previous_rate_when_the_solver_fails_near_it(monkeypatch):
    """A solver that fails above a tenth of the previous member's rate (as a real one can near a
    tight rate): the bisection alone ends far below it, and the previous certificate, which holds
    for the relaxed member, is re-verified and kept."""
    from cmas_leader.synthesis import solve, synthesize

    cfg = load_config(SYNTHESIS_CONFIGS / "bounded.yaml")
    previous = synthesize(cfg)
    assert isinstance(previous, Certified)
    rate = certified_rate_of(previous)
    real = solve._solve_as_given

    def flaky(config, progress=None, advise=True):
        if config.parameters.decay_rate > 0.1 * rate:
            return "no certificate"
        return real(config, progress, advise)

    monkeypatch.setattr(solve, "_solve_as_given", flaky)
    member = with_parameter(cfg, "feedback_bounds.scale", 2.0)
    out = maximize_decay_rate(member, start=previous)
    assert isinstance(out, Certified)
    assert certified_rate_of(out) >= rate
    assert np.allclose(out.config.parameters.feedback_bounds, 2.0 * cfg.parameters.feedback_bounds)
    assert verify_certificate(
        out.config.formulation, out.config.space, out.config.parameters, out.F, out.certificate
    ).passed
