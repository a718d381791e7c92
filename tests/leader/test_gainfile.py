"""Gain files (hash, validation, verify), the Appendix transcription and the convex law.

``cmas synth --verify`` (its exit codes and output) is tested in tests/tools/test_synth_command.py."""

import json
import math

import numpy as np
import pytest
from support import GAINS

from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import (
    GainFileError,
    GainSet,
    content_hash,
    load_gainfile,
    load_gains,
    verify,
    write_gainfile,
)
from cmas_leader.qlpv import PAPER_SPACE
from cmas_leader.tracking import ReferenceSample, tracking_error
from synthesized_gains import synthesized_gainfile


@pytest.fixture(scope="module")
def repaired(tmp_path_factory):
    """The content of a repaired gain file synthesized from the shipped config (once per session)."""
    return json.loads(synthesized_gainfile("repaired", tmp_path_factory).read_text())


def rewrite(tmp_path, data, rehash=True, name="g.json"):
    """Write ``data`` as a gain file; with ``rehash`` the hash is made to match (a forger's
    edit), otherwise the stored hash is kept (a careless edit)."""
    data = json.loads(json.dumps(data))
    if rehash:
        data["sha256"] = content_hash(data)
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def expect_refused(path, field, words):
    with pytest.raises(GainFileError) as info:
        load_gainfile(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {field}:"), msg
    assert words in msg, msg
    return msg


# --- round trip, atomic write ----------------------------------------------------------------


def test_round_trip_and_readable(tmp_path, repaired):
    path = tmp_path / "copy.json"
    write_gainfile(path, repaired)
    gains = load_gains(path)
    np.testing.assert_array_equal(gains.F, np.array(repaired["F"]))
    np.testing.assert_array_equal(gains.bounds, np.array(repaired["bounds"]))
    assert gains.formulation == "repaired" and gains.certified
    text = path.read_text()
    assert '"F": [' in text and "\n" in text  # human-readable, one matrix row per line
    assert [p.name for p in tmp_path.iterdir()] == ["copy.json"]  # no temp file left


def test_write_replaces_atomically(tmp_path, repaired):
    path = tmp_path / "g.json"
    path.write_text("old content")
    write_gainfile(path, repaired)
    assert load_gainfile(path).certified
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.json"]


# --- tampering -------------------------------------------------------------------------------


def test_edited_gain_is_a_hash_mismatch(tmp_path, repaired):
    data = json.loads(json.dumps(repaired))
    data["F"][5][1][2] += 0.01
    path = rewrite(tmp_path, data, rehash=False)
    expect_refused(path, "sha256", "hash mismatch")


def test_wrong_hash_is_refused(tmp_path, repaired):
    data = dict(repaired, sha256="0" * 64)
    expect_refused(rewrite(tmp_path, data, rehash=False), "sha256", "hash mismatch")


def test_forged_gain_with_a_fresh_hash_fails_verification(tmp_path, repaired):
    data = json.loads(json.dumps(repaired))
    data["F"][5][1][2] += 0.01
    path = rewrite(tmp_path, data)
    report = verify(path)
    assert not report.passed
    failed = [c.name for c in report.checks if not c.ok]
    assert any("S_i = I F_i" in n for n in failed)


def test_forged_bounds_with_a_fresh_hash_fail_verification(tmp_path, repaired):
    data = json.loads(json.dumps(repaired))
    data["bounds"][0] = [-20.0, 20.0]  # omega_r box the certificate was not made for
    report = verify(rewrite(tmp_path, data))
    assert not report.passed
    assert not next(c for c in report.checks if c.name.startswith("Psi_i")).ok


@pytest.mark.parametrize(
    "edit,field,words",
    [
        (lambda d: d.update(F=d["F"][:31]), "F", "expected shape (32, 2, 3)"),
        (lambda d: d["F"][0].append([1.0, 2.0, 3.0]), "F[0]", "expected shape"),
        (lambda d: d["F"][0][0].__setitem__(0, "x"), "F[0][0][0]", "expected a finite number"),
        (lambda d: d.update(bounds=d["bounds"][:4]), "bounds", "expected shape (5, 2)"),
        (lambda d: d["bounds"].__setitem__(1, [0.2, 0.1]), "bounds", "lower 0.2 must be < upper"),
        (lambda d: d.update(formulation="magic"), "formulation", "expected one of"),
        (lambda d: d.update(certified="yes"), "certified", "expected true or false"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
        (lambda d: d.pop("verification"), "verification", "missing"),
        (lambda d: d["certificate"].update(P=d["certificate"]["P"][:3]), "certificate.P", "expected shape (32, 3, 3)"),
        (lambda d: d["parameters"].update(G=[[1, 2]]), "parameters.G", "expected shape (3, 2)"),
        (lambda d: d.update(vertex_model="full"), "vertex_model", "uses 'small_error'"),
        (
            lambda d: d.update(scheduling_variables=list(reversed(d["scheduling_variables"]))),
            "vertex_order",
            "does not describe",
        ),
    ],
)
def test_malformed_files_are_refused_naming_the_field(tmp_path, repaired, edit, field, words):
    data = json.loads(json.dumps(repaired))
    edit(data)
    expect_refused(rewrite(tmp_path, data), field, words)


def test_bounds_not_matching_the_expected_box(tmp_path, repaired):
    path = rewrite(tmp_path, repaired)
    other = np.array(repaired["bounds"])
    other[1] = [0.0, 0.2]
    with pytest.raises(GainFileError, match=r"bounds: .* do not match the expected"):
        load_gains(path, expected_bounds=other)
    load_gains(path, expected_bounds=np.array(repaired["bounds"]))


# --- the Appendix ----------------------------------------------------------------------------


def test_appendix_file_is_uncertified_and_says_why():
    path = GAINS / "paper-appendix.json"
    gf = load_gainfile(path)
    assert not gf.certified and gf.certificate is None
    report = verify(path)
    assert not report.certified and not report.passed
    loops = report.checks[0]
    assert sum(not p for p in loops.passed) == 20  # 20 of 32 frozen vertex loops unstable
    notes = " ".join(report.notes)
    assert "no certificate" in notes and "20 of 32" in notes
    assert "Theorem 1 with F fixed" in notes and "infeasible" in notes
    near = np.abs(gf.F - gf.parameters.G.T / gf.parameters.mu).max()
    assert near < 0.24


def test_appendix_transcription_follows_the_vertex_order():
    """The per-bit pattern of the Appendix gains (errata 6) holds in the transcription."""
    F = load_gains(GAINS / "paper-appendix.json").F
    bits = PAPER_SPACE.vertex_bits()  # columns: omega_r, v_r, e_y, e_x, e_c
    assert np.all((F[:, 1, 0] > 0) == (bits[:, 0] == 1))  # omega_r bit flips F(2,1)
    assert np.all((F[:, 0, 1] > 0) == (bits[:, 2] == 0))  # e_y bit flips F(1,2)
    assert np.all(np.isclose(F[:, 1, 1], -5.855) == (bits[:, 3] == 1))  # e_x bit shifts F(2,2)
    assert np.all((F[:, 1, 2] < -0.002) == ((bits[:, 1] == 1) & (bits[:, 3] == 0)))
    assert np.allclose(F[:, 0, 0], -6.95, atol=0.003)


@pytest.mark.parametrize("name", ["repaired", "bounded"])
def test_shipped_gain_files_verify(name):
    report = verify(GAINS / f"{name}.json")
    assert report.passed, report.render()


# --- the convex law --------------------------------------------------------------------------


def gain_set(F):
    return GainSet("paper", PAPER_SPACE.names, PAPER_SPACE.bounds, F, False)


def test_law_is_eq_20_with_the_feedforward():
    rng = np.random.default_rng(1)
    F = rng.standard_normal((32, 2, 3))
    ctrl = ConvexController(gain_set(F))
    ref = ReferenceSample(1.0, 0.5, 0.3, 0.15, 0.2)
    pose = np.array([0.8, 0.2, 0.1])
    out = ctrl.command(pose, ref)
    e = tracking_error(pose, ref)
    zeta = np.array([0.2, 0.15, e[1], e[0], e[3]])
    rho, _ = PAPER_SPACE.memberships(zeta)
    u_b = -np.einsum("i,ijk,k->j", rho, F, e[:3])
    np.testing.assert_allclose(out.u_b, u_b)
    np.testing.assert_allclose(out.zeta, zeta)
    assert out.v == pytest.approx(0.15 * e[3] + u_b[0])
    assert out.omega == pytest.approx(0.2 + u_b[1])
    assert ctrl.name == "convex" and not out.zeta_clipped


def test_sign_convention_of_the_appendix():
    """F_11 = -6.95 gives v_b = 6.95 e_x, hence de_x/dt = -v_b = -6.95 e_x."""
    F = np.zeros((32, 2, 3))
    F[:, 0, 0] = -6.95
    ctrl = ConvexController(gain_set(F))
    ref = ReferenceSample(1.0, 0.0, 0.0, 0.1, 0.0)
    out = ctrl.command(np.array([0.9, 0.0, 0.0]), ref)  # 0.1 m behind
    assert out.u_b[0] == pytest.approx(6.95 * 0.1)


def test_clipped_evaluations_are_counted():
    ctrl = ConvexController(gain_set(np.zeros((32, 2, 3))))
    ref = ReferenceSample(0.0, 0.0, 0.0, 0.1, 0.0)
    ctrl.command(np.array([-0.1, 0.0, 0.0]), ref)  # inside the box
    out = ctrl.command(np.array([-5.0, 0.0, 0.0]), ref)  # e_x = 5 > 4
    assert out.zeta_clipped
    ctrl.command(np.array([0.0, 0.0, 0.0]), ReferenceSample(0.0, 0.0, 0.0, 0.1, 4.0))
    report = ctrl.clip_report()
    assert report["evaluations"] == 3 and report["clipped"] == 2
    assert report["clipped_e_x"] == 1 and report["clipped_omega_r"] == 1
    ctrl.reset_counters()
    assert ctrl.clip_report()["clipped"] == 0


def test_non_finite_pose_is_refused():
    ctrl = ConvexController(gain_set(np.zeros((32, 2, 3))))
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.command(np.array([math.nan, 0.0, 0.0]), ReferenceSample(0, 0, 0, 0.1, 0))


def test_gain_set_shape_is_checked():
    with pytest.raises(ValueError, match=r"\(32, 2, 3\)"):
        gain_set(np.zeros((8, 2, 3)))


def test_controller_from_the_shipped_file():
    ctrl = ConvexController.from_file(GAINS / "repaired.json")
    out = ctrl.command(np.array([2.0, 2.0, np.pi / 2]), ReferenceSample(2.0, 0.0, np.pi / 2, 0.2, 0.1))
    assert np.isfinite([out.v, out.omega]).all()
    assert out.u_b[0] < 0  # 2 m ahead of the reference: slow down
