"""The LMIs as numpy functions of their unknowns (Theorem 1; the bounded PDC design) and the exact
affine map the solver is given."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import product
from typing import Any

import numpy as np

from cmas_leader.synthesis.config import BoundedParameters, TheoremOneParameters


@dataclass(frozen=True)
class Unknowns:
    """The LMI unknowns laid out in one flat vector; symmetric ones by their upper triangle."""

    specs: tuple[tuple[str, tuple[int, ...], bool], ...]

    def _size(self, shape: tuple[int, ...], symmetric: bool) -> int:
        if symmetric:
            n = shape[-1]
            return int(np.prod(shape[:-2], dtype=int)) * n * (n + 1) // 2
        return int(np.prod(shape, dtype=int))

    @property
    def size(self) -> int:
        return sum(self._size(s, sym) for _, s, sym in self.specs)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        out, offset = {}, 0
        for name, shape, symmetric in self.specs:
            k = self._size(shape, symmetric)
            chunk = np.asarray(z[offset : offset + k], dtype=float)
            offset += k
            if symmetric:
                n = shape[-1]
                iu = np.triu_indices(n)
                m = np.zeros(shape)
                tri = chunk.reshape(shape[:-2] + (len(iu[0]),))
                m[..., iu[0], iu[1]] = tri
                m[..., iu[1], iu[0]] = tri
                out[name] = m
            else:
                out[name] = chunk.reshape(shape)
        return out


LmiFunction = Callable[[Mapping[str, np.ndarray]], dict[str, np.ndarray]]


def _t(m: np.ndarray) -> np.ndarray:
    return np.swapaxes(m, -1, -2)


def _block(rows: list[list[np.ndarray]]) -> np.ndarray:
    """np.block over the last two axes of stacks of matrices."""
    return np.concatenate([np.concatenate(r, axis=-1) for r in rows], axis=-2)


def theorem1_unknowns(n_vertices: int, with_S: bool = True) -> Unknowns:
    specs: list[tuple[str, tuple[int, ...], bool]] = [
        ("N", (3, 3), False),
        ("O", (3, 3), False),
        ("K", (2, 3), False),
        ("I", (2, 2), False),
        ("X", (3, 3), True),
    ]
    if with_S:
        specs.append(("S", (n_vertices, 2, 3), False))
    specs.append(("P", (n_vertices, 3, 3), True))
    return Unknowns(tuple(specs))


def theorem1_blocks(
    A: np.ndarray,
    B: np.ndarray,
    params: TheoremOneParameters,
    c: Mapping[str, np.ndarray],
    *,
    slack: float = 0.0,
    decay_rate: float | None = None,
) -> dict[str, np.ndarray]:
    """The matrices of Theorem 1 at every vertex (affine in the unknowns ``c``).

    ``Psi`` (l, 8, 8), eqs. (25)-(26), must be < 0; ``lyapunov`` (l, 3, 3), the left side of
    (23), must be > 0; ``P`` (l, 3, 3) must be > 0. With the performance options: the decay rate
    alpha (``params.decay_rate``, or ``decay_rate`` if given) adds 2 alpha P_i to Psi's (1,1)
    block (dV/dt + 2 alpha V < 0); ``params.effort`` adds the identity to its (3,3) block
    (dV/dt + |u|^2 < 0) and the family ``energy`` (l * 4, 1, 1), E - c^T P_i c at every vertex
    and initial-error corner c, which must be >= 0. ``slack`` asks that much more of the energy
    bound (E (1 - slack)) and of the decay rate (alpha (1 + slack)).
    """
    G, mu, phi, sigma = params.G, params.mu, params.phi, params.sigma
    alpha = (params.decay_rate if decay_rate is None else decay_rate) * (1.0 + slack)
    N, O, K, I, X, S, P = (c[k] for k in ("N", "O", "K", "I", "X", "S", "P"))
    l = A.shape[0]
    GS = G @ S
    NA = N @ A
    KB = K @ B
    psi11 = phi * X + GS + _t(GS) - (NA + _t(NA))
    if alpha:
        psi11 = psi11 + 2.0 * alpha * P
    psi21 = N.T + P - O @ A + sigma * GS
    psi22 = np.broadcast_to(O + O.T, (l, 3, 3))
    psi31 = -_t(B) @ N.T - K @ A + I.T @ G.T + mu * S
    psi32 = sigma * I.T @ G.T + K - _t(B) @ O.T
    psi33 = mu * (I + I.T) - KB - _t(KB)
    if params.effort is not None:
        psi33 = psi33 + np.eye(2)
    psi = _block([[psi11, _t(psi21), _t(psi31)], [psi21, psi22, _t(psi32)], [psi31, psi32, psi33]])
    out = {"Psi": psi, "lyapunov": P - P.mean(axis=0) + X / l, "P": P}
    if params.effort is not None:
        levels = corner_levels(P, params.effort.initial_error).reshape(-1, 1, 1)
        out["energy"] = params.effort.energy * (1.0 - slack) - levels
    return out


def theorem1_decay_part(P: np.ndarray) -> np.ndarray:
    """d Psi_i / d alpha: 2 P_i in the (1,1) block, zero elsewhere (l, 8, 8)."""
    out = np.zeros(P.shape[:-2] + (8, 8))
    out[..., :3, :3] = 2.0 * P
    return out


def pdc_unknowns(n_vertices: int) -> Unknowns:
    return Unknowns((("Q", (3, 3), True), ("Y", (n_vertices, 2, 3), False)))


def initial_error_corners(half_widths: np.ndarray) -> np.ndarray:
    """The corners of the initial-error box, one of each +/- pair (the ellipsoid is symmetric)."""
    signs = np.array([(1.0,) + s for s in product((1.0, -1.0), repeat=2)])
    return signs * half_widths


def corner_levels(P: np.ndarray, half_widths: np.ndarray) -> np.ndarray:
    """c^T P_i c at every vertex i and corner c of the initial-error box (l, 4): V(0) from the box
    is at most their maximum (each is convex in c, and V(0) a convex combination over i)."""
    corners = initial_error_corners(half_widths)
    return np.einsum("ca,lab,cb->lc", corners, P, corners)


def pdc_pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i <= j, of the relaxed double-sum conditions."""
    i, j = np.triu_indices(m)
    return i, j


def pdc_blocks(
    A: np.ndarray, B: np.ndarray, params: BoundedParameters, c: Mapping[str, np.ndarray], *, slack: float = 0.0
) -> dict[str, np.ndarray]:
    """The bounded PDC design's matrices (affine in the unknowns Q, Y_i = F_i Q).

    ``decay`` (Theta_ii, Theta_ij + Theta_ji for i < j, with Theta_ij = A_i Q + Q A_i^T
    - B_i Y_j - Y_j^T B_i^T + 2 alpha Q) must be <= 0; ``input`` ([[ubar_k^2, Y_i[k]],
    [Y_i[k]^T, Q]]) and ``containment`` ([[1, c^T], [c, Q]] at the initial-error corners) must be
    >= 0; ``Q`` must be > 0. ``slack`` tightens every specification by that fraction.
    """
    Q, Y = c["Q"], c["Y"]
    m = A.shape[0]
    alpha = params.decay_rate * (1.0 + slack)
    AQ = A @ Q
    BY = B[:, None] @ Y[None, :]  # (m, m, 3, 3): B_i Y_j
    theta = (AQ + _t(AQ))[:, None] - BY - _t(BY) + 2.0 * alpha * Q
    i, j = pdc_pairs(m)
    decay = np.where((i == j)[:, None, None], theta[i, j], theta[i, j] + theta[j, i])
    ubar2 = (params.feedback_bounds * (1.0 - slack)) ** 2
    rows = Y.reshape(m * 2, 1, 3)  # row k of Y_i at index 2 i + k
    corner_scale = 1.0 / np.sqrt(1.0 - slack)  # holds the corners with V <= 1 - slack
    corners = (initial_error_corners(params.initial_error) * corner_scale)[:, None, :]
    q = np.broadcast_to(Q, (m * 2, 3, 3))
    input_blocks = _block([[np.tile(ubar2, m)[:, None, None], rows], [_t(rows), q]])
    qc = np.broadcast_to(Q, (corners.shape[0], 3, 3))
    contain = _block([[np.ones((corners.shape[0], 1, 1)), corners], [_t(corners), qc]])
    return {"decay": decay, "input": input_blocks, "containment": contain, "Q": Q[None]}


def affine_maps(unknowns: Unknowns, lmis: LmiFunction) -> dict[str, tuple[Any, np.ndarray, tuple]]:
    """For each LMI family: (C, c0, shape) with vec(blocks(z)) = C z + c0 exactly."""
    n = unknowns.size
    zero = lmis(unknowns.unpack(np.zeros(n)))
    import scipy.sparse as sp  # noqa: PLC0415 (loading a gain file needs this module, not scipy.sparse)

    columns: dict[str, list[np.ndarray]] = {k: [] for k in zero}
    unit = np.zeros(n)
    for k in range(n):
        unit[k] = 1.0
        values = lmis(unknowns.unpack(unit))
        unit[k] = 0.0
        for name, blocks in values.items():
            columns[name].append((blocks - zero[name]).ravel())
    return {
        name: (sp.csc_matrix(np.stack(columns[name], axis=1)), zero[name].ravel(), zero[name].shape) for name in zero
    }
