"""Kanayama's law itself, by hand, at reference speeds other than 1 (where v_r's factor shows)."""

import math

import numpy as np
import pytest

from cmas_leader.kanayama import KanayamaController
from cmas_leader.tracking import ReferenceSample


def by_hand(pose, ref, kx, ky, ktheta):
    """Kanayama et al. (1990): the robot-frame error, then v and omega, written out."""
    x, y, phi = pose
    dx, dy = ref.x - x, ref.y - y
    e_x = math.cos(phi) * dx + math.sin(phi) * dy
    e_y = -math.sin(phi) * dx + math.cos(phi) * dy
    e_theta = ref.phi - phi
    v = ref.v * math.cos(e_theta) + kx * e_x
    omega = ref.omega + ref.v * (ky * e_y + ktheta * math.sin(e_theta))
    return v, omega, (e_x, e_y)


@pytest.mark.parametrize("v_r", [0.2, 0.5, 3.0])
@pytest.mark.parametrize("gains", [(1.0, 25.0, 10.0), (10.0, 64.0, 16.0)], ids=["defaults", "kanayama-1990"])
def test_command_is_the_law_at_reference_speeds_other_than_one(v_r, gains):
    kx, ky, ktheta = gains
    law = KanayamaController(kx, ky, ktheta)
    ref = ReferenceSample(x=1.0, y=2.0, phi=0.7, v=v_r, omega=0.15)
    for pose in ((0.4, 2.5, 0.2), (1.3, 1.1, -0.4), (1.0, 2.0, 0.7)):
        out = law.command(np.array(pose), ref)
        v, omega, (e_x, e_y) = by_hand(pose, ref, kx, ky, ktheta)
        assert out.v == pytest.approx(v, rel=1e-12, abs=1e-12)
        assert out.omega == pytest.approx(omega, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(out.error[:2], (e_x, e_y), atol=1e-12)
        # the split v = v_r e_c + v_b, omega = omega_r + omega_b
        assert out.u_b[0] == pytest.approx(kx * e_x, abs=1e-12)
        assert out.u_b[1] == pytest.approx(omega - ref.omega, abs=1e-12)


def test_omega_feedback_scales_with_the_reference_speed():
    """omega_b = v_r (k_y e_y + k_theta e_s): doubling v_r doubles it; at v_r = 0 it vanishes."""
    law = KanayamaController()
    pose = np.array([0.0, -0.3, 0.1])

    def omega_b(v_r):
        return law.command(pose, ReferenceSample(0.5, 0.2, 0.4, v_r, 0.05)).u_b[1]

    assert omega_b(0.4) == pytest.approx(2.0 * omega_b(0.2), rel=1e-12)
    assert omega_b(0.0) == 0.0
    assert abs(omega_b(0.2)) > 0.1  # the pose is off the reference: the term is not trivially 0


# -- what is proved: V-dot <= 0 everywhere, yet e = (0, 0, pi) is an equilibrium (docs/results.md) ------
TUNED = (4.555, 8.0, 2.954)  # paper.yaml's leader.kanayama


def pose_at(error, ref: ReferenceSample) -> np.ndarray:
    """The pose whose error against ``ref`` is (e_x, e_y, e_theta), e_x, e_y in the robot's frame."""
    e_x, e_y, e_theta = error
    phi = ref.phi - e_theta
    dx = math.cos(phi) * e_x - math.sin(phi) * e_y  # the world-frame offset to the reference
    dy = math.sin(phi) * e_x + math.cos(phi) * e_y
    return np.array([ref.x - dx, ref.y - dy, phi])


def error_rate(law: KanayamaController, error, ref: ReferenceSample) -> np.ndarray:
    """d(e_x, e_y, e_theta)/dt of the closed loop in continuous time, no saturation (Kanayama et
    al. 1990): e_x' = omega e_y - v + v_r cos e_theta, e_y' = -omega e_x + v_r sin e_theta,
    e_theta' = omega_r - omega, with (v, omega) the law's at that error."""
    out = law.command(pose_at(error, ref), ref)
    e_x, e_y, e_theta = error
    return np.array(
        [
            out.omega * e_y - out.v + ref.v * math.cos(e_theta),
            -out.omega * e_x + ref.v * math.sin(e_theta),
            ref.omega - out.omega,
        ]
    )


@pytest.mark.parametrize("gains", [(1.0, 25.0, 10.0), TUNED], ids=["defaults", "tuned"])
@pytest.mark.parametrize(("v_r", "omega_r"), [(0.2, 0.1), (1.0, -0.4)])
def test_the_robot_on_the_reference_facing_backwards_is_an_equilibrium(gains, v_r, omega_r):
    """e = (0, 0, pi): v = -v_r, omega = omega_r, so the reversed robot rides along with the
    reference and no error changes, in the kinematics and in the code's eq. (17) model alike. The
    law's asymptotic stability is therefore not global."""
    from cmas_leader.qlpv import PAPER_SPACE, input_matrix, state_matrix

    law = KanayamaController(*gains)
    ref = ReferenceSample(x=1.0, y=2.0, phi=0.7, v=v_r, omega=omega_r)
    out = law.command(np.array([1.0, 2.0, 0.7 - math.pi]), ref)
    assert out.v == pytest.approx(-v_r, abs=1e-15) and out.omega == pytest.approx(omega_r, abs=1e-14)
    np.testing.assert_allclose(out.error, [0.0, 0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(error_rate(law, (0.0, 0.0, math.pi), ref), 0.0, atol=1e-14)
    e_x, e_y, e_s, e_c = out.error
    zeta = np.array([omega_r, v_r, e_y, e_x, e_c])  # PAPER_SPACE's order
    e_dot = state_matrix(PAPER_SPACE, zeta) @ out.error[:3] + input_matrix(PAPER_SPACE, zeta) @ out.u_b
    np.testing.assert_allclose(e_dot, 0.0, atol=1e-14)
    # the world velocity is the reference's: backwards along a heading turned by pi
    world = out.v * np.array([math.cos(0.7 - math.pi), math.sin(0.7 - math.pi)])
    np.testing.assert_allclose(world, v_r * np.array([math.cos(0.7), math.sin(0.7)]), atol=1e-15)


@pytest.mark.parametrize("gains", [(1.0, 25.0, 10.0), TUNED], ids=["defaults", "tuned"])
def test_kanayamas_lyapunov_function_never_grows_and_is_4_over_ky_at_the_reversed_equilibrium(gains):
    """V = e_x^2 + e_y^2 + 2 (1 - cos e_theta) / k_y has V' = -2 k_x e_x^2 - 2 v_r k_theta
    sin^2(e_theta) / k_y <= 0 for v_r >= 0 at every error (the 1990 proof); V' = 0 and V = 4 / k_y
    at e = (0, 0, pi), so only the starts with V < 4 / k_y are sure to reach e = 0."""
    kx, ky, ktheta = gains
    law = KanayamaController(*gains)
    rng = np.random.default_rng(1)
    for _ in range(300):
        x, y, phi = (float(u) for u in rng.normal(size=3))
        ref = ReferenceSample(x, y, phi, v=float(rng.uniform(0.0, 2.0)), omega=float(rng.normal()))
        e_x, e_y = (float(u) for u in rng.normal(scale=2.0, size=2))
        e_theta = float(rng.uniform(-math.pi, math.pi))
        error = (e_x, e_y, e_theta)
        rate = error_rate(law, error, ref)
        v_dot = 2 * e_x * rate[0] + 2 * e_y * rate[1] + 2 * math.sin(e_theta) * rate[2] / ky
        closed_form = -2 * kx * e_x**2 - 2 * ref.v * ktheta * math.sin(e_theta) ** 2 / ky
        assert v_dot == pytest.approx(closed_form, abs=1e-9) and closed_form <= 0.0


def test_a_start_with_the_heading_off_by_less_than_pi_can_converge_to_the_reversed_equilibrium():
    """(0, 0, pi) is a saddle: its linearisation has one unstable eigenvalue and two stable ones,
    so starts on its stable manifold (some with |e_theta| < pi) converge to it, not to e = 0.
    Integrated in continuous time (RK4, 1 ms) from 1e-3 along the slower stable eigenvector: after
    3 s the error is nearer (0, 0, pi) than at the start; from the same distance along the unstable
    eigenvector it is farther. Neither |e_theta| < pi nor V' <= 0 is enough for convergence to 0."""
    kx, ky, ktheta = TUNED
    law = KanayamaController(*TUNED)
    ref = ReferenceSample(0.0, 0.0, 0.0, 0.2, 0.1)  # a constant reference velocity: the paper's circle
    v_r, w_r = ref.v, ref.omega
    jacobian = np.array(
        [[-kx, w_r, 0.0], [-w_r, 0.0, -v_r], [0.0, -v_r * ky, v_r * ktheta]]
    )  # in (e_x, e_y, e_theta - pi)
    values, vectors = np.linalg.eig(jacobian)
    assert np.isreal(values).all() and sorted(np.sign(values.real)) == [-1, -1, 1], values
    equilibrium = np.array([0.0, 0.0, math.pi])
    h = 1e-3

    def flow(error: np.ndarray, seconds: float) -> np.ndarray:  # the error's own time, the reference's speeds fixed
        for _ in range(round(seconds / h)):
            k1 = error_rate(law, error, ref)
            k2 = error_rate(law, error + 0.5 * h * k1, ref)
            k3 = error_rate(law, error + 0.5 * h * k2, ref)
            k4 = error_rate(law, error + h * k3, ref)
            error = error + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return error

    slow_stable = vectors[:, np.argmax(np.where(values.real < 0, values.real, -np.inf))].real
    unstable = vectors[:, np.argmax(values.real)].real
    assert abs(slow_stable[2]) > 0.1 * np.linalg.norm(slow_stable), "the manifold leaves e_theta = pi"
    start = equilibrium + 1e-3 * slow_stable / np.linalg.norm(slow_stable) * np.sign(-slow_stable[2])
    assert abs(start[2]) < math.pi, "the heading is off by less than pi"
    end = flow(start, 3.0)
    assert np.linalg.norm(end - equilibrium) < 0.5 * np.linalg.norm(start - equilibrium), (start, end)
    away = flow(equilibrium + 1e-3 * unstable / np.linalg.norm(unstable), 3.0)
    assert np.linalg.norm(away - equilibrium) > 5e-3
