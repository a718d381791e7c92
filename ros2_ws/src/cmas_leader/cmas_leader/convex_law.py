"""The gain-scheduled convex tracking law of eq. (20) (ROS-free).

    e = [e_x, e_y, e_s, e_c]                       (eq. 13, ``tracking_error``)
    zeta = the scheduling variables of the gain set, e.g. [omega_r, v_r, e_y, e_x, e_c]
    u_b = [v_b, omega_b] = -sum_i rho_i(zeta) F_i [e_x, e_y, e_s]
    v = v_r e_c + v_b,   omega = omega_r + omega_b  (Section 4)

zeta is clipped to the synthesis box for the memberships; every clipped evaluation (a value
outside its bounds by more than ``cmas_leader.qlpv.BOX_TOLERANCE`` of the box's width) is counted,
in total and per scheduling variable, because outside the box the gains carry no guarantee.
``cmas_leader.scheduling_fit`` refuses, before a run, gains whose box misses the reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cmas_leader.gainfile import GainSet, load_gains
from cmas_leader.qlpv import signal_index
from cmas_leader.tracking import ControlOutput, ReferenceSample, tracking_error


class ConvexController:
    """The convex law with the gains of a ``GainSet`` (any formulation, same vertex order)."""

    name = "convex"

    def __init__(self, gains: GainSet):
        self.gains = gains
        self.space = gains.space
        self._signal_index = signal_index(self.space)
        self._gain_rows = np.ascontiguousarray(gains.F.reshape(self.space.n_vertices, 6))
        self.reset_counters()

    @classmethod
    def from_file(cls, path: str | Path) -> ConvexController:
        return cls(load_gains(path))

    def reset_counters(self) -> None:
        self.evaluations = 0
        self.clipped_evaluations = 0
        self.clipped_by_variable = np.zeros(self.space.p, dtype=int)

    def clip_report(self) -> dict[str, int]:
        """How often each scheduling variable left its box, and the totals."""
        report = {"evaluations": self.evaluations, "clipped": self.clipped_evaluations}
        report.update({f"clipped_{n}": int(c) for n, c in zip(self.space.names, self.clipped_by_variable)})
        return report

    def feedback(self, zeta: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, bool]:
        """u_b = -sum rho_i(zeta) F_i state, and whether zeta was clipped (counted)."""
        rho, outside = self.space.memberships(zeta)
        gain = (rho @ self._gain_rows).reshape(2, 3)
        self.evaluations += 1
        clipped = bool(outside.any())
        if clipped:
            self.clipped_evaluations += 1
            self.clipped_by_variable += outside
        return -(gain @ state), clipped

    def command(self, pose: np.ndarray, ref: ReferenceSample) -> ControlOutput:
        """The command v, omega for a robot at ``pose`` = (x, y, phi) tracking ``ref``."""
        error = tracking_error(pose, ref)
        signals = np.array((ref.omega, ref.v, error[0], error[1], error[2], error[3]))
        if not np.isfinite(signals).all():
            raise ValueError(f"non-finite pose or reference: pose={pose}, ref={ref}")
        zeta = signals[self._signal_index]
        u_b, clipped = self.feedback(zeta, error[:3])
        return ControlOutput(
            v=float(ref.v * error[3] + u_b[0]),
            omega=float(ref.omega + u_b[1]),
            error=error,
            u_b=u_b,
            zeta=zeta,
            zeta_clipped=clipped,
        )
