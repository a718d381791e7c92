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
