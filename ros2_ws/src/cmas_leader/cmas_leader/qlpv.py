"""The convex qLPV tracking-error model of Section 4 (ROS-free, numpy only).

The controllable error e = [e_x, e_y, e_s] obeys eq. (17),

    de/dt = A(zeta) e + B(zeta) u_b,   A = [[0, w_r, 0], [-w_r, 0, v_r], [0, 0, 0]],
                                       B = [[-1, e_y], [0, -e_x], [0, -e_c]],

and is written as the convex blend of eq. (18) over the 2**p vertices of a box of scheduling
variables zeta (default: the paper's five, zeta = [omega_r, v_r, e_y, e_x, e_c], Section 6.1).

Vertex order (used by every gain file): vertex index i = 0 .. 2**p - 1 read as p bits, zeta_1 the
most significant; bit 0 takes the lower bound, whose membership is eta_0 = (upper - zeta) /
(upper - lower) (eq. 3), bit 1 the upper bound, eta_1 = 1 - eta_0. rho_i is the product of one
eta per variable (eq. 2).

A value counts as outside its box (clipped) only beyond ``BOX_TOLERANCE`` of the box's width, so
that rounding and ripple are no excursion: the paper circle's v_r = 0.2 m/s computes as
0.2 + 3e-17 at some instants, a waypoint path's speed ripples by about 1e-6 of itself, and the box
[0.1, 0.2] holds both. The memberships are clipped all the same; within the tolerance no eta
moves by more than ``BOX_TOLERANCE``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Signals a scheduling variable may name, in the order of ``signal_vector``.
SIGNALS = ("omega_r", "v_r", "e_x", "e_y", "e_s", "e_c")

#: Vertex models: ``full`` is eq. (17)/(18) as printed; ``small_error`` evaluates B at
#: e_x = e_y = 0 (errata 5: the bilinear e_y*omega_b, -e_x*omega_b terms are dropped).
VERTEX_MODELS = ("full", "small_error")

_MODEL_NEEDS = {
    "full": ("omega_r", "v_r", "e_y", "e_x", "e_c"),
    "small_error": ("omega_r", "v_r", "e_c"),
}

N_STATES = 3
N_INPUTS = 2

#: how far outside its box, as a fraction of the box's width, a value may fall and count as inside
BOX_TOLERANCE = 1e-4


class SchedulingSpaceError(ValueError):
    """A scheduling box or model that cannot be built (names, bounds, shapes)."""


@dataclass(frozen=True)
class SchedulingSpace:
    """A box of p named scheduling variables: ``bounds[j] = [lower_j, upper_j]`` in zeta order."""

    names: tuple[str, ...]
    bounds: np.ndarray
    _bits: np.ndarray = field(init=False, repr=False, compare=False)
    _eta_index: np.ndarray = field(init=False, repr=False, compare=False)
    _lower: np.ndarray = field(init=False, repr=False, compare=False)
    _upper: np.ndarray = field(init=False, repr=False, compare=False)
    _inv_width: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        bounds = np.array(self.bounds, dtype=float)
        if bounds.ndim != 2 or bounds.shape[1] != 2 or bounds.shape[0] != len(names):
            raise SchedulingSpaceError(f"bounds must be {len(names)} [lower, upper] pairs, got shape {bounds.shape}")
        if len(names) == 0:
            raise SchedulingSpaceError("at least one scheduling variable is needed")
        unknown = [n for n in names if n not in SIGNALS]
        if unknown:
            raise SchedulingSpaceError(f"unknown scheduling variable(s) {unknown}; expected names from {list(SIGNALS)}")
        if len(set(names)) != len(names):
            raise SchedulingSpaceError(f"scheduling variables repeated: {list(names)}")
        for name, (lo, hi) in zip(names, bounds):
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise SchedulingSpaceError(f"bounds of {name} must be finite, got [{lo}, {hi}]")
            if not lo < hi:
                raise SchedulingSpaceError(f"bounds of {name}: lower {lo} must be < upper {hi}")
        bounds.setflags(write=False)
        p = len(names)
        bits = (np.arange(2**p)[:, None] >> np.arange(p - 1, -1, -1)[None, :]) & 1
        bits.setflags(write=False)
        # eta is laid out as [eta_0 of every variable, eta_1 of every variable]
        eta_index = bits * p + np.arange(p)[None, :]
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "_bits", bits)
        object.__setattr__(self, "_eta_index", eta_index)
        # contiguous copies: the 50 Hz path must not pay for slicing
        object.__setattr__(self, "_lower", bounds[:, 0].copy())
        object.__setattr__(self, "_upper", bounds[:, 1].copy())
        object.__setattr__(self, "_inv_width", 1.0 / (bounds[:, 1] - bounds[:, 0]))

    @property
    def p(self) -> int:
        return len(self.names)

    @property
    def n_vertices(self) -> int:
        return 2**self.p

    @property
    def lower(self) -> np.ndarray:
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        return self._upper

    def vertex_bits(self) -> np.ndarray:
        """(l, p) array of 0/1: bit j of vertex i, zeta_1 the most significant."""
        return self._bits

    def vertices(self) -> np.ndarray:
        """(l, p) array: the zeta of every vertex in the documented order."""
        return np.where(self._bits == 1, self.upper, self.lower)

    def vertex_label(self, i: int) -> str:
        """'omega_r=-3.14, v_r=0, ...' for vertex i."""
        return ", ".join(f"{n}={z:g}" for n, z in zip(self.names, self.vertices()[i]))

    def outside(self, zeta: np.ndarray) -> np.ndarray:
        """Mask of the entries of zeta (..., p) outside the box by more than ``BOX_TOLERANCE``."""
        eta_1 = (np.asarray(zeta, dtype=float) - self._lower) * self._inv_width
        return np.abs(eta_1 - 0.5) > 0.5 + BOX_TOLERANCE

    def clip(self, zeta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """zeta clipped to the box and the mask of the entries that were outside it (:meth:`outside`)."""
        zeta = np.asarray(zeta, dtype=float)
        return np.minimum(np.maximum(zeta, self._lower), self._upper), self.outside(zeta)

    def memberships(self, zeta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """rho(zeta) of eqs. (2)-(3) for zeta of shape (..., p), clipped to the box first.

        Returns (rho of shape (..., l), outside mask of shape (..., p), as :meth:`outside`).
        """
        eta_1 = (np.asarray(zeta, dtype=float) - self._lower) * self._inv_width
        clipped = np.minimum(np.maximum(eta_1, 0.0), 1.0)
        eta = np.concatenate((1.0 - clipped, clipped), axis=-1)
        return eta[..., self._eta_index].prod(axis=-1), np.abs(eta_1 - 0.5) > 0.5 + BOX_TOLERANCE

    def subspace(self, names: Sequence[str]) -> tuple[SchedulingSpace, np.ndarray]:
        """The box of the named variables alone, and the map vertex i -> its sub-vertex.

        Summing rho over the vertices that share a sub-vertex gives the sub-space memberships,
        so gains on the sub-space map to this space without changing the blended law.
        """
        missing = [n for n in names if n not in self.names]
        if missing:
            raise SchedulingSpaceError(f"{missing} are not scheduling variables of {self.names}")
        cols = [self.names.index(n) for n in names]
        sub = SchedulingSpace(tuple(names), self.bounds[cols])
        sub_bits = self._bits[:, cols]
        weights = 2 ** np.arange(len(cols) - 1, -1, -1)
        return sub, sub_bits @ weights


PAPER_SPACE = SchedulingSpace(
    names=("omega_r", "v_r", "e_y", "e_x", "e_c"),
    bounds=np.array([[-np.pi, np.pi], [0.0, 0.2], [-4.0, 4.0], [-6.5, 4.0], [0.1, 1.0]]),
)


def signal_vector(omega_r: float, v_r: float, error: np.ndarray) -> np.ndarray:
    """The signals of ``SIGNALS`` from the reference velocities and e = [e_x, e_y, e_s, e_c]."""
    return np.array([omega_r, v_r, error[0], error[1], error[2], error[3]])


def signal_index(space: SchedulingSpace) -> np.ndarray:
    """Index into ``signal_vector`` that yields zeta in the order of ``space``."""
    return np.array([SIGNALS.index(n) for n in space.names])


def _check_model(space: SchedulingSpace, vertex_model: str) -> None:
    if vertex_model not in VERTEX_MODELS:
        raise SchedulingSpaceError(f"unknown vertex model {vertex_model!r}; expected one of {list(VERTEX_MODELS)}")
    missing = [n for n in _MODEL_NEEDS[vertex_model] if n not in space.names]
    if missing:
        raise SchedulingSpaceError(
            f"the {vertex_model} model needs scheduling variables {missing}, not in {list(space.names)}"
        )


def model_variables(vertex_model: str) -> tuple[str, ...]:
    """The scheduling variables a vertex model depends on."""
    return _MODEL_NEEDS[vertex_model]


def state_matrix(space: SchedulingSpace, zeta: np.ndarray) -> np.ndarray:
    """A(zeta) of eq. (17) for zeta of shape (..., p): shape (..., 3, 3)."""
    _check_model(space, "small_error")
    zeta = np.asarray(zeta, dtype=float)
    w = zeta[..., space.names.index("omega_r")]
    v = zeta[..., space.names.index("v_r")]
    a = np.zeros(zeta.shape[:-1] + (N_STATES, N_STATES))
    a[..., 0, 1] = w
    a[..., 1, 0] = -w
    a[..., 1, 2] = v
    return a


def input_matrix(space: SchedulingSpace, zeta: np.ndarray, vertex_model: str = "full") -> np.ndarray:
    """B(zeta) of eq. (17) for zeta of shape (..., p): shape (..., 3, 2).

    ``small_error`` takes e_x = e_y = 0 (errata 5).
    """
    _check_model(space, vertex_model)
    zeta = np.asarray(zeta, dtype=float)
    b = np.zeros(zeta.shape[:-1] + (N_STATES, N_INPUTS))
    b[..., 0, 0] = -1.0
    b[..., 2, 1] = -zeta[..., space.names.index("e_c")]
    if vertex_model == "full":
        b[..., 0, 1] = zeta[..., space.names.index("e_y")]
        b[..., 1, 1] = -zeta[..., space.names.index("e_x")]
    return b


def vertex_matrices(space: SchedulingSpace, vertex_model: str = "full") -> tuple[np.ndarray, np.ndarray]:
    """(A_i, B_i) of eq. (18) at every vertex, shapes (l, 3, 3) and (l, 3, 2), vertex order."""
    zeta = space.vertices()
    return state_matrix(space, zeta), input_matrix(space, zeta, vertex_model)
