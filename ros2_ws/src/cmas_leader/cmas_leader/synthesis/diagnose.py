"""Why Theorem 1 is infeasible on given data, from the data alone (no solver involved)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cmas_leader.qlpv import SchedulingSpace, input_matrix, vertex_matrices
from cmas_leader.synthesis.config import TheoremOneParameters


def multiplier_closed_loops(A: np.ndarray, B: np.ndarray, params: TheoremOneParameters):
    """F0_i = (sigma G^T B_i + mu I)^-1 G^T (I + sigma A_i): on the subspace where both
    multiplier terms of (27) vanish, Psi_i < 0 forces A_i - B_i F0_i Hurwitz (errata 4).

    Returns (det(sigma G^T B_i + mu I), F0 (nan where singular), max Re eig(A_i - B_i F0_i)).
    """
    G, mu, sigma = params.G, params.mu, params.sigma
    M = sigma * G.T @ B + mu * np.eye(2)
    det = np.linalg.det(M)
    F0 = np.full((A.shape[0], 2, 3), np.nan)
    rate = np.full(A.shape[0], np.inf)
    ok = np.abs(det) > 1e-12 * np.abs(M).max(axis=(1, 2)) ** 2
    F0[ok] = np.linalg.solve(M[ok], G.T @ (np.eye(3) + sigma * A[ok]))
    rate[ok] = np.linalg.eigvals(A[ok] - B[ok] @ F0[ok]).real.max(axis=1)
    return det, F0, rate


def structural_vertices(A: np.ndarray, params: TheoremOneParameters) -> list[tuple[int, int]]:
    """(vertex, state k) where A_i's column k and G's row k are zero: Psi_i[k, k] = phi X_kk."""
    out = []
    zero_g = np.all(params.G == 0, axis=1)
    for i in range(A.shape[0]):
        for k in np.flatnonzero(zero_g & np.all(A[i] == 0, axis=0)):
            out.append((i, int(k)))
    return out


def _common_values(space: SchedulingSpace, indices: Sequence[int]) -> list[str]:
    if not len(indices):
        return []
    bits = space.vertex_bits()[list(indices)]
    vals = space.vertices()[list(indices)]
    return [f"{n} = {vals[0, j]:g}" for j, n in enumerate(space.names) if np.all(bits[:, j] == bits[0, j])]


def _ranges(indices: Sequence[int]) -> str:
    """Sorted indices as runs: ``0-9, 12-13``."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(f"{r[0]}" if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


STATE_NAMES = ("e_x", "e_y", "e_s")


@dataclass(frozen=True)
class Theorem1Diagnosis:
    """Why Theorem 1 cannot hold on this data, from the data alone."""

    space: SchedulingSpace
    vertex_model: str
    structural: tuple[tuple[int, int], ...]  # (vertex, state) with Psi_i[k,k] = phi X_kk
    multiplier_det: np.ndarray  # det(sigma G^T B_i + mu I) per vertex
    hurwitz_rate: np.ndarray  # max Re eig(A_i - B_i F0_i) per vertex (inf if singular)
    solver_status: str
    sigma_GT: np.ndarray  # sigma G^T, for locating where the multiplier turns singular
    mu: float

    @property
    def failing_vertices(self) -> tuple[int, ...]:
        """Vertices that violate the necessary condition: A_i - B_i F0_i not Hurwitz."""
        return tuple(int(i) for i in np.flatnonzero(~(self.hurwitz_rate < 0)))

    @property
    def proves_infeasible(self) -> bool:
        return bool(self.structural) or bool(self.failing_vertices)

    def _sign_change(self) -> tuple[str, float, str] | None:
        """(variable, zero, text) when det(sigma G^T B_i + mu I) changes sign with one variable."""
        det = self.multiplier_det
        if np.all(det > 0) or np.all(det < 0):
            return None
        bits = self.space.vertex_bits()
        neg = det < 0
        first = int(np.argmax(neg))
        for j, name in enumerate(self.space.names):
            if not np.all(neg == (bits[:, j] == bits[first, j])):
                continue
            lo, hi = self.space.bounds[j]
            side = lo if bits[first, j] == 0 else hi
            zero = self._det_zero(first, j)
            return (
                name,
                zero,
                (
                    f"det(sigma G^T B_i + mu I) < 0 at the {int(neg.sum())} vertices with {name} = "
                    f"{side:g} and > 0 at the others: sigma G^T B(zeta) + mu I is singular at "
                    f"{name} = {zero:.4g}, inside [{lo:g}, {hi:g}], so the multiplier "
                    f"[G; sigma G; mu I] I cannot serve the whole box"
                ),
            )
        return (
            "",
            float("nan"),
            (
                f"det(sigma G^T B_i + mu I) changes sign between vertices "
                f"({int(neg.sum())} negative): it is singular inside the box"
            ),
        )

    def _det_zero(self, vertex: int, j: int) -> float:
        """Where det(sigma G^T B + mu I) vanishes on the edge from ``vertex`` along variable j."""
        zeta = self.space.vertices()[vertex].copy()
        lo, hi = self.space.bounds[j]

        def det(x: float) -> float:
            zeta[j] = x
            B = input_matrix(self.space, zeta, self.vertex_model)
            return float(np.linalg.det(self.sigma_GT @ B + self.mu * np.eye(2)))

        a, b = lo, hi
        for _ in range(100):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if np.sign(det(mid)) == np.sign(det(a)) else (a, mid)
        return 0.5 * (a + b)

    def render(self) -> str:
        s = self.space
        l = s.n_vertices
        lines = [
            f"Theorem 1 ({self.vertex_model} vertex model, {l} vertices) is infeasible: "
            f"the solver reports '{self.solver_status}'."
        ]
        if not self.proves_infeasible:
            lines.append(
                "The data-only necessary conditions hold at every vertex; the solver's "
                "verdict is not explained by them (try the other solver, or relax G, mu, "
                "sigma, phi)."
            )
            return "\n".join(lines)
        lines.append("Why, from the data alone (no solver involved):")
        step = 1
        struct_v = sorted({i for i, _ in self.structural})
        if struct_v:
            states = sorted({STATE_NAMES[k] for _, k in self.structural})
            common = _common_values(s, struct_v)
            lines.append(
                f" {step}. At {len(struct_v)} vertices ({_ranges(struct_v)}; all with "
                f"{', '.join(common) or 'no common value'}) the {'/'.join(states)} column of A_i "
                f"and the {'/'.join(states)} row of G are zero, so Psi_i[{states[0]},{states[0]}]"
                f" = phi X[{states[0]},{states[0]}]; summing (23) over delta gives X > 0, so "
                f"Psi_i < 0 is impossible there, whatever the solver."
            )
            step += 1
        fail = self.failing_vertices
        if fail:
            lines.append(
                f" {step}. Necessary condition: where both multiplier terms of (27) vanish, "
                f"Psi_i < 0 forces A_i - B_i F0_i Hurwitz with F0_i = (sigma G^T B_i + mu I)^-1 "
                f"G^T (I + sigma A_i), which depends on the data alone. It fails at {len(fail)} of "
                f"{l} vertices: {_ranges(fail)}."
            )
            rest = [i for i in fail if i not in struct_v]
            if struct_v:
                lines.append(
                    f"    {len([i for i in fail if i in struct_v])} of them are the "
                    f"vertices of step 1 (an uncontrolled mode, eigenvalue 0)."
                )
            if rest:
                common = _common_values(s, rest)
                worst = max(rest, key=lambda i: self.hurwitz_rate[i])
                lines.append(
                    f"    The other {len(rest)} ({_ranges(rest)}) all have "
                    f"{', '.join(common) or 'no common value'}; worst max Re eig "
                    f"{self.hurwitz_rate[worst]:.4g} at vertex {worst} "
                    f"({s.vertex_label(worst)})."
                )
            change = self._sign_change()
            if change:
                lines.append(f"    {change[2]}.")
        lines.append("What to change:")
        if struct_v:
            common = _common_values(s, struct_v)
            lines.append(
                f" - move the box off {' and '.join(common) or 'those vertices'} so that "
                f"e_s enters every vertex model (errata 5 takes v_r in [0.1, 0.2]);"
            )
        change = self._sign_change()
        if change or [i for i in fail if i not in struct_v]:
            where = f"keep {change[0]} on one side of {change[1]:.4g}, " if change and change[0] else ""
            lines.append(
                " - keep sigma G^T B_i + mu I nonsingular with one sign of det over the "
                f"box: use the small-error vertex model (B at e_x = e_y = 0), {where}or "
                "retune G, sigma, mu;"
            )
        lines.append(
            " - 'formulation: repaired' (config/synthesis/repaired.yaml) does both and is "
            "feasible; 'formulation: bounded' adds input bounds."
        )
        return "\n".join(lines)


def diagnose_theorem1(
    space: SchedulingSpace, vertex_model: str, params: TheoremOneParameters, solver_status: str = "not solved"
) -> Theorem1Diagnosis:
    A, B = vertex_matrices(space, vertex_model)
    det, _, rate = multiplier_closed_loops(A, B, params)
    return Theorem1Diagnosis(
        space,
        vertex_model,
        tuple(structural_vertices(A, params)),
        det,
        rate,
        solver_status,
        params.sigma * params.G.T,
        params.mu,
    )
