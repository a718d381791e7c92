"""The Kanayama et al. (1990) tracking law, the baseline beside the convex controller (ROS-free).

Y. Kanayama, Y. Kimura, F. Miyazaki, T. Noguchi, "A stable tracking control method for an
autonomous mobile robot", ICRA 1990:

    v     = v_r cos(e_theta) + k_x e_x
    omega = omega_r + v_r (k_y e_y + k_theta sin(e_theta))

with (e_x, e_y) the position error in the robot frame and e_theta = phi_r - phi. In the error
variables of eq. (13), cos(e_theta) = e_c and sin(e_theta) = e_s, so the law has the same
structure as the convex one, v = v_r e_c + v_b, omega = omega_r + omega_b, with
u_b = [k_x e_x, v_r (k_y e_y + k_theta e_s)]. In continuous time and without saturation, for any
positive gains and v_r > 0, V = e_x^2 + e_y^2 + 2 (1 - cos e_theta) / k_y never grows, so e = 0 is
stable and every start with V < 4 / k_y converges to it; it is not global: e = (0, 0, pi) is an
(unstable) equilibrium (docs/results.md, section 7).

Default gains. Linearised about the reference, e_x decays at rate k_x and (e_y, e_theta) has the
characteristic polynomial s^2 + v_r k_theta s + v_r^2 k_y. The defaults k_x = 1 /s,
k_y = 25 /m^2, k_theta = 10 /m give, at the paper's v_r = 0.2 m/s, a critically damped
(k_theta^2 = 4 k_y) lateral loop with natural frequency v_r sqrt(k_y) = 1 rad/s and a 1 s
longitudinal time constant: fast against the 63 s lap, yet gentle enough that a small robot's
actuator limits (0.22 m/s, 2.84 rad/s) are only saturated during the initial transient.
Kanayama's paper used k_x = 10, k_y = 64, k_theta = 16 for faster vehicles.

Tuned gains. These defaults are a hand choice, not a tuned one, and a comparison against them says
little. The shipped scenarios carry gains tuned by a documented procedure
(``cmas_tools.analysis.tuning``: a grid over (k_x, k_y, k_theta), then a compass search, least
time-RMS position error of the leader on the scenario, offline, within the peak |v|, |omega| of
the design it is compared with; ``benchmarks/tune_kanayama.py``) in their ``leader.kanayama``;
this class's defaults are the untuned law "Kanayama at its defaults" names. docs/results.md has
the figures.
"""

from __future__ import annotations

import numpy as np

from cmas_common.fields import Fields
from cmas_leader.convex_law import ControlBatch, tracking_errors
from cmas_leader.tracking import ControlOutput, ReferenceSample, tracking_error

__all__ = ["KanayamaController"]


class KanayamaController:
    """Kanayama's tracking law with the :class:`~cmas_leader.tracking.TrackingController` protocol.

    Parameters
    ----------
    kx : 1/s, > 0.
    ky : 1/m^2, > 0.
    ktheta : 1/m, > 0.
    """

    name = "kanayama"

    def __init__(self, kx: float = 1.0, ky: float = 25.0, ktheta: float = 10.0):
        gains = Fields.arguments(kx=kx, ky=ky, ktheta=ktheta)
        self.kx, self.ky, self.ktheta = (gains.number(k, positive=True) for k in ("kx", "ky", "ktheta"))

    def command(self, pose: np.ndarray, ref: ReferenceSample) -> ControlOutput:
        """The command for a robot at ``pose`` = (x, y, phi) tracking ``ref``."""
        error = tracking_error(pose, ref)
        e_x, e_y, e_s, e_c = error
        v_b = self.kx * e_x
        omega_b = ref.v * (self.ky * e_y + self.ktheta * e_s)
        return ControlOutput(v=ref.v * e_c + v_b, omega=ref.omega + omega_b, error=error, u_b=np.array([v_b, omega_b]))

    def command_batch(self, poses: np.ndarray, ref: ReferenceSample) -> ControlBatch:
        """:meth:`command` for R robots at ``poses`` (R, 3) tracking the same ``ref``, row r equal
        to ``command(poses[r], ref)`` bit for bit (the same operations, elementwise)."""
        error = tracking_errors(poses, ref)
        e_x, e_y, e_s, e_c = error.T
        v_b = self.kx * e_x
        omega_b = ref.v * (self.ky * e_y + self.ktheta * e_s)
        return ControlBatch(
            v=ref.v * e_c + v_b,
            omega=ref.omega + omega_b,
            error=error,
            u_b=np.column_stack([v_b, omega_b]),
            zeta=np.zeros((len(error), 0)),
            zeta_clipped=np.zeros(len(error), dtype=bool),
        )

    def __repr__(self) -> str:
        return f"KanayamaController(kx={self.kx}, ky={self.ky}, ktheta={self.ktheta})"
