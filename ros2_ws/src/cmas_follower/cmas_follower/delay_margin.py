"""Delay margins of the consensus protocol of Section 5 under a uniform delay (ROS-free).

The derivation is ``docs/robustness.md`` ("Delay margin: theory"); this module computes its
results from L + M. Notation: A = L + M with eigenvalues lambda = |lambda| e^{i theta}
(Re lambda > 0 when every follower has a path from the leader), K = D + M = diag(k_i),
k_i = d_i + m_i, W = [a_ij], h the control period (1 / rates.control).

Where the delay sits decides everything:

- (a) **received values delayed, own value current** -- what cmas runs: a follower's own
  heading is its odometry at the step and its speed v_i is its own internal state, while the
  neighbours' and the leader's values are the last messages heard:
  x_i' = -k_i x_i(t) + sum_j a_ij x_j(t - tau) + m_i x_0(t - tau).
  Stable for every tau (:func:`edge_delay_certificate`); the delay only adds lag
  (:func:`ramp_lag`).
- (b) **the own value delayed too** (an odometry or actuator delay on the robot's own loop):
  x' = -A x(t - tau) + M 1 x_0(t - tau). Stable iff tau < tau* =
  min over eigenvalues (pi/2 - |theta|) / |lambda| (:func:`common_delay_margin`).
- (c) **sampled, as the code runs** (heading channel: phi_{k+1} = phi_k + h omega_k with omega_k
  from values d steps old; speed channel: the exact zero-order-hold update of
  :class:`~cmas_follower.consensus.FollowerConsensus`): :func:`sampled_common_delay_margin` (b
  sampled, in closed form), :func:`sampled_edge_delay_margin` (a sampled) and
  :func:`sampled_spectral_radius`, the exact test of any (own, received) pair of step delays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmas_common.fields import Fields
from cmas_follower.graph import CommunicationGraph, GraphError

__all__ = [
    "DelayMargins",
    "common_delay_margin",
    "consensus_matrix",
    "delay_margins",
    "edge_delay_certificate",
    "eigenvalue_margin",
    "ramp_lag",
    "sampled_common_delay_margin",
    "sampled_edge_delay_margin",
    "sampled_spectral_radius",
]

CHANNELS = ("heading", "speed")


def consensus_matrix(graph) -> np.ndarray:
    """L + M of ``graph``, checked: a :class:`CommunicationGraph` or an (N, N) array L + M.

    An array is read back as weights (a_ij = -entry off the diagonal, m_i = row sum, since L has
    zero row sums); a negative weight, a non-square or non-finite array, or a follower without a
    path from the leader raises :class:`~cmas_follower.graph.GraphError`.
    """
    if not isinstance(graph, CommunicationGraph):
        A = np.asarray(graph, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise GraphError(f"L_plus_M: expected a square (N, N) matrix, got shape {A.shape}")
        if not np.all(np.isfinite(A)):
            raise GraphError("L_plus_M: entries must be finite")
        W = -(A - np.diag(np.diag(A)))
        m = A.sum(axis=1)
        bad = [(int(i), int(j)) for i, j in zip(*np.nonzero(W < 0))]
        if bad:
            raise GraphError(f"L_plus_M: off-diagonal entries must be <= 0 (weights a_ij >= 0), positive at {bad}")
        negative = [int(i) for i in np.nonzero(m < -1e-12 * np.abs(A).max())[0]]
        if negative:
            raise GraphError(
                f"L_plus_M: row sums are the leader weights m_i and must be >= 0, negative in rows {negative}"
            )
        graph = CommunicationGraph(range(len(A)), W, np.clip(m, 0.0, None))
    graph.check_leader_reachable()
    return graph.L_plus_M


def _period(period) -> float:
    return Fields.arguments(error=GraphError, period=period).number("period", positive=True)


def _steps(name: str, value) -> int:
    return Fields.arguments(error=GraphError, **{name: value}).integer(name, minimum=0)


def _channel(channel) -> str:
    return Fields.arguments(error=GraphError, channel=channel).text("channel", choices=CHANNELS)


# -- continuous time -------------------------------------------------------------------------


def common_delay_margin(graph) -> float:
    """Case (b): tau* (s) of x' = -(L + M) x(t - tau) + M 1 x_0(t - tau).

    tau* = min over the eigenvalues lambda = |lambda| e^{i theta} of L + M of
    (pi/2 - |theta|) / |lambda|: stable for tau < tau*, unstable above. For a symmetric L + M
    (theta = 0) it is the first-order formula pi / (2 lambda_max).
    """
    return min(eigenvalue_margin(lam) for lam in np.linalg.eigvals(consensus_matrix(graph)))


def eigenvalue_margin(lam: complex, period: float | None = None) -> float:
    """The delay margin of one mode x' = -lam x(t - tau) (Re lam > 0).

    Continuous (``period`` None): (pi/2 - |theta|) / |lam| s, lam = |lam| e^{i theta}.
    Sampled, x_{k+1} = x_k - h lam x_{k-d}: the largest whole d that is stable, -1 if even
    d = 0 is not. Its roots cross the unit circle at z = e^{+-i w}, 2 sin(w/2) = h |lam|, when
    d = d_c = (pi/2 - |theta| - w/2) / w; stable for d < d_c. As h -> 0,
    d_c h -> (pi/2 - |theta|) / |lam| - h/2: the hold adds half a period of delay.
    """
    lam = complex(lam)
    if not (math.isfinite(lam.real) and math.isfinite(lam.imag)) or lam.real <= 0:
        raise GraphError(f"lam: expected an eigenvalue with a positive real part, got {lam!r}")
    theta = abs(math.atan2(lam.imag, lam.real))
    if period is None:
        return (math.pi / 2 - theta) / abs(lam)
    x = _period(period) * abs(lam) / 2
    if x >= 1:  # the d + 1 roots multiply to modulus h|lam| >= 2: one is outside, at every d
        return -1.0
    w = 2 * math.asin(x)
    d_c = (math.pi / 2 - theta - w / 2) / w
    return float(max(math.ceil(d_c - 1e-12) - 1, -1))


def ramp_lag(graph, received_delay: float = 0.0, own_delay: float = 0.0) -> np.ndarray:
    """Steady-state lag (s) of each follower behind a leader value ramping at a constant rate.

    With x_0 = r t, x_i -> r (t - l_i), l = (L + M)^-1 (1 + (received_delay - own_delay) K 1),
    K 1 = d_i + m_i; multiply by r (e.g. omega_r, rad/s) for the heading lag in rad. It holds
    for the continuous model and, exactly, for the sampled one with delays of whole steps
    (received_delay = d h). With own_delay = received_delay (case b) the lag is the
    undelayed (L + M)^-1 1; with own_delay = 0 (case a) the delay adds
    received_delay * (L + M)^-1 K 1, i.e. received_delay per hop from the leader (a weighted hop
    count).
    """
    A = consensus_matrix(graph)
    args = Fields.arguments(error=GraphError, received_delay=received_delay, own_delay=own_delay)
    tau_n, tau_o = args.number("received_delay", nonnegative=True), args.number("own_delay", nonnegative=True)
    k = np.diag(A)
    return np.linalg.solve(A, 1.0 + (tau_n - tau_o) * k)


# -- sampled (what the code runs) ------------------------------------------------------------


def _taps(A: np.ndarray, h: float, own_steps: int, received_steps: int, channel: str) -> list[np.ndarray]:
    """x_{k+1} = sum_j C_j x_{k-j}: the coefficient matrices of one channel's error dynamics."""
    n = len(A)
    k = np.diag(A)
    W = np.diag(k) - A
    C = [np.zeros((n, n)) for _ in range(max(own_steps, received_steps) + 1)]
    if channel == "heading":  # phi_{k+1} = phi_k + h (-K phi_{k-d_own} + W phi_{k-d})
        C[0] += np.eye(n)
        C[own_steps] -= h * np.diag(k)
        C[received_steps] += h * W
    else:  # v_{k+1} = e^{-k h} v_k + (1 - e^{-k h}) / k (W v_{k-d}), the exact hold update
        C[0] += np.diag(np.exp(-k * h))
        C[received_steps] += np.diag(-np.expm1(-k * h) / k) @ W
    return C


def sampled_spectral_radius(graph, period: float, received_steps: int, own_steps: int = 0, channel="heading") -> float:
    """Spectral radius of the sampled error dynamics (< 1: stable), exactly as the code runs.

    ``received_steps`` d: the neighbours' and the leader's values are d control steps old;
    ``own_steps``: the follower's own heading is that many steps old (an odometry delay; only
    the heading channel has a measured own value: v_i is internal, so ``own_steps`` must be 0
    for ``channel='speed'``). The radius is that of the block-companion matrix of the delayed
    recursion (size N (max(d, own) + 1)).
    """
    A = consensus_matrix(graph)
    h, channel = _period(period), _channel(channel)
    d, d_own = _steps("received_steps", received_steps), _steps("own_steps", own_steps)
    if channel == "speed" and d_own:
        raise GraphError(
            "own_steps: the speed channel has no delayed own value (v_i is the follower's internal state), expected 0"
        )
    C = _taps(A, h, d_own, d, channel)
    n, depth = len(A), len(C)
    T = np.zeros((n * depth, n * depth))
    T[:n] = np.hstack(C)
    T[n:, : n * (depth - 1)] = np.eye(n * (depth - 1))
    return float(np.max(np.abs(np.linalg.eigvals(T))))


def sampled_common_delay_margin(graph, period: float) -> int:
    """Case (b) sampled, heading channel: the largest d (steps) for which
    phi_{k+1} = phi_k - h (L + M) phi_{k-d} (+ leader terms) is stable; -1 if unstable at d = 0.

    det((z - 1) z^d I + h (L + M)) is the product over the eigenvalues lambda of L + M of
    z^d (z - 1) + h lambda (triangularise L + M), so d* is the least of
    :func:`eigenvalue_margin` (lambda, h) over them.
    """
    A = consensus_matrix(graph)
    h = _period(period)
    return int(min(eigenvalue_margin(lam, h) for lam in np.linalg.eigvals(A)))


def edge_delay_certificate(graph, period: float | None = None, channel="heading") -> float:
    """Case (a): a number < 1 proves stability for EVERY delay of the received values.

    Continuous time (``period`` None): the small-gain ratio max_i sum_j a_ij w_j / (k_i w_i) of
    the delayed neighbour input to the follower's own decay, in the weighted max-norm of
    w = (L + M)^-1 1 > 0 (the Razumikhin argument of docs/robustness.md). Since
    k_i w_i = 1 + sum_j a_ij w_j it is < 1 for every graph with a path from the leader: the
    number says how much room there is, the proof needs no condition. Sampled: the spectral
    radius of the comparison matrix |C_own| + |C_received| of :func:`sampled_spectral_radius`'s
    recursion; < 1 bounds |x_k| by a positive system that decays whatever the delay. It is < 1
    at every period for the speed channel, and for the heading channel whenever h k_i <= 1.
    """
    A = consensus_matrix(graph)
    if period is None:
        w = np.linalg.solve(A, np.ones(len(A)))
        W = np.diag(np.diag(A)) - A
        return float(np.max((W @ w) / (np.diag(A) * w)))
    C0, C1 = _taps(A, _period(period), 0, 1, _channel(channel))
    return float(np.max(np.abs(np.linalg.eigvals(np.abs(C0) + np.abs(C1)))))


def _acyclic(A: np.ndarray) -> bool:
    """Whether no follower hears itself through other followers (W nilpotent: a DAG, e.g. a tree)."""
    B = (A - np.diag(np.diag(A))) != 0
    P = B.copy()
    for _ in range(len(A)):
        if not P.any():
            return True
        P = (P.astype(int) @ B.astype(int)) > 0
    return not P.any()


def sampled_edge_delay_margin(graph, period: float, channel="heading", max_steps: int = 200) -> float:
    """Case (a) sampled: the largest d (steps) of received-value delay that stays stable.

    ``math.inf`` when :func:`edge_delay_certificate` proves every delay stable, or when no
    follower hears itself through others (a DAG such as the paper's tree: the recursion is then
    block triangular and each follower's own factor |1 - h k_i| < 1 decides, for every d);
    otherwise the delays 0..``max_steps`` are tried with :func:`sampled_spectral_radius` and the last d before
    the first unstable one is returned (-1: unstable at d = 0). A graph stable up to
    ``max_steps`` without a certificate is an error: no margin can be stated.
    """
    A = consensus_matrix(graph)
    h, channel = _period(period), _channel(channel)
    if edge_delay_certificate(A, h, channel) < 1:
        return math.inf
    if _acyclic(A):  # triangular in a topological order: the spectrum is each follower's own, 1 - h k_i or 0
        own = np.abs(1.0 - h * np.diag(A)) if channel == "heading" else np.exp(-h * np.diag(A))
        return math.inf if np.all(own < 1) else -1.0
    max_steps = _steps("max_steps", max_steps)
    for d in range(max_steps + 1):
        if sampled_spectral_radius(A, h, d, 0, channel) >= 1:
            return float(d - 1)
    raise GraphError(
        f"max_steps: stable for every delay up to {max_steps} steps but not certified for all; raise max_steps"
    )


# -- a summary -------------------------------------------------------------------------------


@dataclass(frozen=True)
class DelayMargins:
    """The margins of one graph at one control period (see the module docstring for the cases)."""

    period: float  # s, control period h
    eigenvalues: tuple[complex, ...]  # of L + M
    common_margin: float  # s, case (b), continuous tau*
    sampled_common_steps: int  # case (b) sampled, heading: largest stable d
    edge_certificate_continuous: float  # < 1: case (a) stable for every delay
    edge_certificate_heading: float  # < 1: case (a) sampled, heading channel, every delay
    edge_certificate_speed: float  # < 1: case (a) sampled, speed channel, every delay
    lag: tuple[float, ...]  # s, undelayed steady ramp lag (L + M)^-1 1
    lag_per_delay: tuple[float, ...]  # s of extra lag per s of received-value delay, (L + M)^-1 K 1

    @property
    def sampled_common_margin(self) -> float:
        """Case (b) sampled, in seconds: the largest stable delay of whole steps."""
        return self.sampled_common_steps * self.period

    def lines(self, followers=None) -> list[str]:
        """A plain-text summary."""
        names = list(followers) if followers is not None else [str(i + 1) for i in range(len(self.lag))]
        eig = ", ".join(f"{z.real:.4g}{z.imag:+.4g}i" for z in self.eigenvalues)
        return [
            f"control period h = {self.period:g} s; eigenvalues of L + M: {eig}",
            f"(a) received values delayed (cmas's message delay): certificates "
            f"{self.edge_certificate_continuous:.4f} (continuous), {self.edge_certificate_heading:.4f} (heading), "
            f"{self.edge_certificate_speed:.4f} (speed); < 1 means stable for every delay",
            f"(b) own value delayed too: tau* = {self.common_margin:.4f} s (continuous); sampled: stable up to "
            f"{self.sampled_common_steps} steps = {self.sampled_common_margin:.4f} s",
            "steady lag behind a ramping leader value, s: "
            + ", ".join(f"{n} {lag:.4g} + {p:.4g} tau" for n, lag, p in zip(names, self.lag, self.lag_per_delay)),
        ]


def delay_margins(graph, period: float) -> DelayMargins:
    """Every margin of :mod:`cmas_follower.delay_margin` for ``graph`` at control period ``period``."""
    A = consensus_matrix(graph)
    k = np.diag(A)
    return DelayMargins(
        period=_period(period),
        eigenvalues=tuple(complex(z) for z in np.linalg.eigvals(A)),
        common_margin=common_delay_margin(A),
        sampled_common_steps=sampled_common_delay_margin(A, period),
        edge_certificate_continuous=edge_delay_certificate(A),
        edge_certificate_heading=edge_delay_certificate(A, period, "heading"),
        edge_certificate_speed=edge_delay_certificate(A, period, "speed"),
        lag=tuple(float(x) for x in np.linalg.solve(A, np.ones(len(A)))),
        lag_per_delay=tuple(float(x) for x in np.linalg.solve(A, k)),
    )
