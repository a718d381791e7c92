"""The verifier's verdicts: the ``certified`` flag counts, and definiteness is judged on the right
eigenvalue (an indefinite P_i, Q or (23) block fails).

Edits are a forger's: the hash is made fresh, so only the verifier stands between the file and
the leader.
"""

import json

import numpy as np
import pytest
from support import GAINS

from cmas_leader.controllers import make_controller
from cmas_leader.gainfile import content_hash, verify, write_gainfile
from cmas_leader.synthesis.verify import Check, VerificationReport, definiteness_check


def shipped(name: str) -> dict:
    return json.loads((GAINS / f"{name}.json").read_text())


def forged(data: dict) -> dict:
    """``data`` with a hash that matches its (edited) content."""
    data = json.loads(json.dumps(data))
    data["sha256"] = content_hash(data)
    return data


def check_named(report: VerificationReport, prefix: str) -> Check:
    return next(c for c in report.checks if c.name.startswith(prefix))


def flip_smallest_eigenvalue(matrix: np.ndarray) -> np.ndarray:
    """``matrix`` (symmetric, > 0) with its smallest eigenvalue negated: indefinite, its largest
    eigenvalue unchanged and positive."""
    values, vectors = np.linalg.eigh(matrix)
    v = vectors[:, 0]
    flipped = matrix - 2.0 * values[0] * np.outer(v, v)
    flipped = 0.5 * (flipped + flipped.T)
    eig = np.linalg.eigvalsh(flipped)
    assert eig[0] < 0 < eig[-1]
    return flipped


# -- the certified flag -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["repaired", "bounded"])
def test_a_file_marked_uncertified_fails_verification_even_with_a_valid_certificate(tmp_path, name):
    data = shipped(name)
    assert verify(forged(data)).passed, "the shipped file verifies as it is"
    data["certified"] = False
    data = forged(data)
    report = verify(data)
    assert not report.passed
    assert not report.certified
    assert "the file says certified=False" in report.render()
    path = tmp_path / "uncertified.json"
    write_gainfile(path, data)
    assert not verify(path).passed
    with pytest.raises(ValueError, match="marked uncertified"):
        make_controller("convex", str(path))


def test_a_report_with_a_failing_check_does_not_pass_however_certified():
    failing = Check("P_i, smallest eigenvalue", "> 0", (1.0, -1.0), (True, False))
    holding = Check("P_i, smallest eigenvalue", "> 0", (1.0, 2.0), (True, True))
    assert not VerificationReport(True, (holding, failing)).passed
    assert not VerificationReport(False, (holding,)).passed
    assert VerificationReport(True, (holding,)).passed


# -- definiteness: the smallest eigenvalue for > 0, the largest for < 0 -------------------------

INDEFINITE = np.diag([3.0, -0.5, 1.0])


@pytest.mark.parametrize("sense", [+1, -1], ids=["> 0", "< 0"])
def test_definiteness_check_fails_an_indefinite_block(sense):
    blocks = np.stack([sense * np.eye(3), sense * INDEFINITE, sense * np.diag([1.0, 2.0, 3.0])])
    check = definiteness_check("blocks", blocks, sense)
    assert check.passed == (True, False, True)
    assert not check.ok
    assert check.requirement == ("> 0" if sense > 0 else "< 0")
    assert check.values[1] == pytest.approx(-0.5 * sense)  # the eigenvalue that decides


def test_a_semidefinite_block_is_no_strict_sign():
    check = definiteness_check("blocks", np.diag([1.0, 0.0, 2.0])[None], +1)
    assert not check.ok


@pytest.mark.parametrize("sense", [+1, -1], ids=["> 0", "< 0"])
def test_a_zero_eigenvalue_is_no_strict_sign_in_either_sense(sense):
    """A block with a zero eigenvalue, or one within rounding of zero (100 n eps ||block||), is
    semidefinite: it fails ``> 0`` and ``< 0`` alike; a block whose deciding eigenvalue clears the
    tolerance passes. Rotated, so the zero comes out of eigvalsh as rounding, not as an exact 0."""
    rotation, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    zero = rotation @ np.diag([1.0, 0.0, 2.0]) @ rotation.T
    tol = 100 * 3 * np.finfo(float).eps * 2.0  # _tolerance of a block of norm 2
    blocks = sense * np.stack(
        [
            np.diag([1.0, 0.0, 2.0]),  # an exact zero
            zero,  # a zero up to rounding
            np.diag([1.0, 0.1 * tol, 2.0]),  # of the right sign, yet within rounding of zero
            np.diag([1.0, 10.0 * tol, 2.0]),  # clear of it: a strict sign
            np.diag([1.0, 1e-6, 2.0]),
        ]
    )
    check = definiteness_check("blocks", blocks, sense)
    assert check.passed == (False, False, False, True, True), check.values
    assert not check.ok and check.values[0] == 0.0 and abs(check.values[1]) < tol
    assert check.values[2] * sense > 0, "the sign alone is not enough"


def test_an_indefinite_P_i_fails_verification():
    data = shipped("repaired")
    P = np.array(data["certificate"]["P"])
    P[7] = flip_smallest_eigenvalue(P[7])
    data["certificate"]["P"] = P.tolist()
    report = verify(forged(data))
    assert not report.passed
    p_check = check_named(report, "P_i,")
    assert not p_check.ok and not p_check.passed[7]
    assert all(p_check.passed[i] for i in range(len(P)) if i != 7)


def test_an_indefinite_23_block_fails_verification():
    """X lowered along the smallest eigenvector of vertex 0's (23) block makes that block indefinite
    and leaves every P_i as it was."""
    data = shipped("repaired")
    c = data["certificate"]
    P, X = np.array(c["P"]), np.array(c["X"])
    n = len(P)
    block = P[0] - P.mean(axis=0) + X / n
    values, vectors = np.linalg.eigh(block)
    v = vectors[:, 0]
    X = X - 2.0 * n * values[0] * np.outer(v, v)
    c["X"] = (0.5 * (X + X.T)).tolist()
    report = verify(forged(data))
    assert not report.passed
    assert check_named(report, "P_i,").ok
    lyapunov = check_named(report, "(23)")
    assert not lyapunov.passed[0]
    new_block = P[0] - P.mean(axis=0) + np.array(c["X"]) / n
    assert np.linalg.eigvalsh(new_block)[-1] > 0  # indefinite, not negative definite


def test_an_indefinite_Q_fails_verification():
    data = shipped("bounded")
    Q = np.array(data["certificate"]["Q"])
    data["certificate"]["Q"] = flip_smallest_eigenvalue(Q).tolist()
    report = verify(forged(data))
    assert not report.passed
    assert not check_named(report, "Q (ellipsoid").ok
