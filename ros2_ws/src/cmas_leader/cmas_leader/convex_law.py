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

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmas_leader.gainfile import GainSet, load_gains
from cmas_leader.qlpv import signal_index
from cmas_leader.tracking import ControlOutput, ReferenceSample, tracking_error


@dataclass(frozen=True)
class ControlBatch:
    """What a tracking controller decided for R robots at one control instant (one per run):
    :class:`~cmas_leader.tracking.ControlOutput`'s fields stacked, ``v``, ``omega``,
    ``zeta_clipped`` (R,), ``error`` (R, 4), ``u_b`` (R, 2), ``zeta`` (R, p) (p = 0 for
    controllers without a scheduling vector)."""

    v: np.ndarray
    omega: np.ndarray
    error: np.ndarray
    u_b: np.ndarray
    zeta: np.ndarray
    zeta_clipped: np.ndarray


def tracking_errors(poses: np.ndarray, ref: ReferenceSample) -> np.ndarray:
    """Eq. (13) for R robots at ``poses`` (R, 3) against one reference sample: (R, 4), each row
    :func:`~cmas_leader.tracking.tracking_error` of that pose bit for bit (the same operations,
    elementwise)."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses: expected shape (R, 3), got {poses.shape}")
    x, y, phi = poses[:, 0], poses[:, 1], poses[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    dx, dy = ref.x - x, ref.y - y
    dphi = ref.phi - phi
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np.sin(dphi), np.cos(dphi)], axis=1)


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

    def command_batch(self, poses: np.ndarray, ref: ReferenceSample) -> ControlBatch:
        """:meth:`command` for R robots at ``poses`` (R, 3) tracking the same ``ref`` (one robot
        per run of a batch), row r equal to ``command(poses[r], ref)`` bit for bit: the same
        operations elementwise, and each blend and feedback product a separate vector-matrix
        and matrix-vector product (``matmul`` over a stack runs the scalar path's kernel per
        item). The clipping counters count every row."""
        error = tracking_errors(poses, ref)
        n = len(error)
        signals = np.column_stack((np.full(n, ref.omega), np.full(n, ref.v), error))
        if not np.isfinite(signals).all():
            bad = np.flatnonzero(~np.isfinite(signals).all(axis=1)).tolist()
            raise ValueError(f"non-finite pose or reference in row(s) {bad}: ref={ref}")
        zeta = signals[:, self._signal_index]
        rho, outside = self.space.memberships(zeta)
        gain = np.matmul(rho[:, None, :], self._gain_rows).reshape(n, 2, 3)
        u_b = -np.matmul(gain, error[:, :3, None])[:, :, 0]
        clipped = np.asarray(outside.any(axis=1))
        self.evaluations += n
        self.clipped_evaluations += int(clipped.sum())
        self.clipped_by_variable += outside.sum(axis=0)
        return ControlBatch(
            v=ref.v * error[:, 3] + u_b[:, 0],
            omega=ref.omega + u_b[:, 1],
            error=error,
            u_b=u_b,
            zeta=zeta,
            zeta_clipped=clipped,
        )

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
