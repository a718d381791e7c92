"""The leader's real closed loop from one control instant to the next, exactly (numpy only).

Between two instants the robot's command (v, omega) is held (zero-order hold) and the reference,
a circle or a line, moves with a constant twist (v_r, omega_r). Both are rigid motions of SE(2),
so the tracking error of eq. (13), the reference's pose in the robot's frame g = T^-1 T_r, moves
as g(h) = exp(-xi h) g(0) exp(xi_r h): with p = (e_x, e_y) and theta = phi_r - phi,

    theta' = theta + (omega_r - omega) h,
    p'     = R(-omega h) (p + R(theta) d(v_r, omega_r) - d(v, omega)),
    d(v, w) = v h (sin(w h) / (w h), w h (1 - cos(w h)) / (w h)^2)   (a twist's chord),

with the command of the convex law (eq. 20) at the instant, saturated by the actuator limits:
v = sat(v_r e_c + v_b), omega = sat(omega_r + omega_b), u_b = -F(zeta) [e_x, e_y, e_s]. No
small-error model, no linearisation: the full bilinear loop, sampled. (The offline simulator
integrates the same motion by RK4 at 200 Hz; the two agree to about 1e-8 m along the paper's run,
tested.)

:func:`error_increment` is written once over :mod:`cmas_leader.validated.interval`'s generic
functions: on floats it is a point simulation, on an ``Interval`` an enclosure, on ``Jet``
variables an enclosure with its Jacobian. The two chord functions are evaluated on intervals as
their Taylor polynomials with a bounded remainder, valid for |w h| <= 1 (a bounded omega below
50 rad/s at 50 Hz guarantees it; elsewhere the enclosure is unbounded, so a check there fails).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cmas_common.actuators import ActuatorLimits
from cmas_leader.gainfile import GainSet
from cmas_leader.synthesis.config import bounded_subspace
from cmas_leader.validated.interval import Interval, Jet, clip, cos, remainder, sin, sqr, sqrt

__all__ = [
    "SampledLoop",
    "sampled_loop",
    "error_increment",
    "pose_error_step",
    "sine_error_increment",
    "sine_error_step",
]


@dataclass(frozen=True)
class SampledLoop:
    """The constants of one control period, as intervals enclosing the real numbers.

    ``gain_low`` (2, 3): F blended over omega_r and v_r at e_c's lower bound; ``gain_step``: the
    gain at e_c's upper bound minus it (F is affine in the clipped e_c between them);
    ``e_c_bounds``: e_c's box; ``v_r``, ``omega_r``, ``period``: the reference twist and the
    control period h; ``v_max``, ``omega_max``: the actuator limits (None: none).
    """

    gain_low: Interval
    gain_step: Interval
    e_c_bounds: tuple[float, float]
    v_r: Interval
    omega_r: Interval
    period: Interval
    v_max: float | None
    omega_max: float | None

    def constants(self, like: Any) -> tuple[Any, Any, Any, Any, Any]:
        """(gain_low, gain_step, v_r, omega_r, h) as intervals, or as floats for a float input."""
        values = (self.gain_low, self.gain_step, self.v_r, self.omega_r, self.period)
        if isinstance(like, (Interval, Jet)):
            return values
        return tuple(v.mid for v in values)  # type: ignore[return-value]


def _membership_intervals(value: Interval, low: float, high: float) -> tuple[Interval, Interval]:
    """(eta_0, eta_1) of eq. (3) over a clipped interval value."""
    eta_1 = (value.clip(low, high) - low) / (Interval(high) - low)
    return 1.0 - eta_1, eta_1


def sampled_loop(
    gains: GainSet, v_r: float, omega_r: float, control_rate: float, limits: ActuatorLimits, tolerance: float = 1e-12
) -> SampledLoop:
    """The loop of a bounded design's gains on a reference of constant twist (v_r, omega_r),
    each widened by ``tolerance`` (relative) so that the real twist and the one the controller
    computes in floats are both inside. ValueError for gains whose F depends on e_x or e_y (only
    the bounded design's 8-vertex gains are supported)."""
    sub, vertex_of = bounded_subspace(gains.space)
    vertex_gains = np.zeros((sub.n_vertices, 2, 3))
    for k in range(sub.n_vertices):
        members = gains.F[vertex_of == k]
        if not np.array_equal(members, np.broadcast_to(members[0], members.shape)):
            raise ValueError(
                "the gains depend on scheduling variables other than omega_r, v_r, e_c: "
                "only a bounded design's gains (8 distinct vertices) can be certified here"
            )
        vertex_gains[k] = members[0]
    h = Interval(1.0) / float(control_rate)
    widen = 1.0 + np.array([-tolerance, tolerance])
    v_twist = Interval(*sorted(v_r * widen))
    w_twist = Interval(*sorted(omega_r * widen))
    names = sub.names
    eta = {
        "omega_r": _membership_intervals(w_twist, *sub.bounds[names.index("omega_r")]),
        "v_r": _membership_intervals(v_twist, *sub.bounds[names.index("v_r")]),
    }
    bits = sub.vertex_bits()
    blended = [Interval(np.zeros((2, 3))), Interval(np.zeros((2, 3)))]
    for k in range(sub.n_vertices):
        weight = eta["omega_r"][bits[k, names.index("omega_r")]] * eta["v_r"][bits[k, names.index("v_r")]]
        corner = bits[k, names.index("e_c")]
        blended[corner] = blended[corner] + weight * vertex_gains[k]
    e_c_low, e_c_high = (float(b) for b in sub.bounds[names.index("e_c")])
    return SampledLoop(
        gain_low=blended[0],
        gain_step=blended[1] - blended[0],
        e_c_bounds=(e_c_low, e_c_high),
        v_r=v_twist,
        omega_r=w_twist,
        period=h,
        v_max=limits.v_max,
        omega_max=limits.omega_max,
    )


def chord_sine(a: Any) -> Any:
    """sin(a) / a (1 at 0); on intervals the degree-4 Taylor polynomial plus a bounded remainder."""
    if isinstance(a, (float, np.floating, np.ndarray)):
        a = np.asarray(a, dtype=float)
        small = np.abs(a) < 1e-3
        safe = np.where(small, 1.0, a)
        return np.where(small, 1.0 - a * a / 6.0 + a**4 / 120.0, np.sin(safe) / safe)
    a2 = sqr(a)
    return _valid_where_small(a, 1.0 - a2 / 6.0 + sqr(a2) / 120.0 + remainder(a, 6, 1.0 / 5000.0))


def chord_versine(a: Any) -> Any:
    """(1 - cos a) / a^2 (1/2 at 0); on intervals likewise."""
    if isinstance(a, (float, np.floating, np.ndarray)):
        a = np.asarray(a, dtype=float)
        small = np.abs(a) < 1e-3
        safe = np.where(small, 1.0, a)
        return np.where(small, 0.5 - a * a / 24.0 + a**4 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    a2 = sqr(a)
    return _valid_where_small(a, 0.5 - a2 / 24.0 + sqr(a2) / 720.0 + remainder(a, 6, 1.0 / 40000.0))


def _valid_where_small(a: Any, enclosure: Any) -> Any:
    """The chord enclosures hold for |a| <= 1 only (alternating series): unbounded elsewhere."""
    value = a.value if isinstance(a, Jet) else a
    large = value.mag > 1.0
    if not large.any():
        return enclosure

    def unbounded(x: Interval, mask: np.ndarray) -> Interval:
        return Interval(np.where(mask, -np.inf, x.lo), np.where(mask, np.inf, x.hi))

    if isinstance(enclosure, Jet):
        return Jet(unbounded(enclosure.value, large), unbounded(enclosure.derivative, large[..., None]))
    return unbounded(enclosure, large)


def error_increment(loop: SampledLoop, e_x: Any, e_y: Any, e_s: Any, e_c: Any) -> tuple[Any, Any, Any, Any, Any]:
    """One control period from the error (e_x, e_y, sin theta, cos theta) at an instant:
    (e_x' - e_x, e_y' - e_y, theta' - theta, v, omega), the command as sent (saturated). The
    increments are computed as such (cos(w h) - 1 = -(w h)^2 (1 - cos(w h)) / (w h)^2), not as a
    difference of two states, so that their enclosures stay as narrow as the step is short."""
    gain_low, gain_step, v_r, omega_r, h = loop.constants(e_x)
    low, high = loop.e_c_bounds
    width = Interval(high) - low if isinstance(h, Interval) else high - low
    eta = (clip(e_c, low, high) - low) / width
    state = (e_x, e_y, e_s)
    feedback = []
    for row in range(2):
        u = 0.0
        for col in range(3):
            u = u + (gain_low[row, col] + eta * gain_step[row, col]) * state[col]
        feedback.append(-u)
    v = clip(v_r * e_c + feedback[0], -_limit(loop.v_max), _limit(loop.v_max))
    omega = clip(omega_r + feedback[1], -_limit(loop.omega_max), _limit(loop.omega_max))
    a = omega * h
    ref_a = omega_r * h
    ref_x, ref_y = v_r * h * chord_sine(ref_a), v_r * h * ref_a * chord_versine(ref_a)
    move_x = e_c * ref_x - e_s * ref_y - v * h * chord_sine(a)  # q - p
    move_y = e_s * ref_x + e_c * ref_y - v * h * a * chord_versine(a)
    c_minus_1, s = -(sqr(a) * chord_versine(a)), sin(a)
    d_x = c_minus_1 * e_x + s * e_y + (1.0 + c_minus_1) * move_x + s * move_y
    d_y = c_minus_1 * e_y - s * e_x + (1.0 + c_minus_1) * move_y - s * move_x
    return d_x, d_y, (omega_r - omega) * h, v, omega


def _limit(bound: float | None) -> float:
    return np.inf if bound is None else bound


def pose_error_step(loop: SampledLoop, e_x: Any, e_y: Any, theta: Any) -> tuple[Any, Any, Any]:
    """:func:`error_step` on (e_x, e_y, theta), theta = phi_r - phi unwrapped: the next such."""
    d_x, d_y, delta, _, _ = error_increment(loop, e_x, e_y, sin(theta), cos(theta))
    return e_x + d_x, e_y + d_y, theta + delta


def sine_error_increment(loop: SampledLoop, e_x: Any, e_y: Any, e_s: Any) -> tuple[Any, Any, Any, Any]:
    """:func:`error_increment` on s = (e_x, e_y, e_s) with |theta| < pi/2 (e_c = +sqrt(1 -
    e_s^2)): (e_x' - e_x, e_y' - e_y, e_s' - e_s, e_c'); the new heading error stays on that
    branch where e_c' > 0."""
    e_c = sqrt(1.0 - sqr(e_s))
    d_x, d_y, delta, _, _ = error_increment(loop, e_x, e_y, e_s, e_c)
    c_minus_1, s = -(sqr(delta) * chord_versine(delta)), sin(delta)
    return d_x, d_y, e_s * c_minus_1 + e_c * s, e_c + e_c * c_minus_1 - e_s * s


def sine_error_step(loop: SampledLoop, e_x: Any, e_y: Any, e_s: Any) -> tuple[Any, Any, Any, Any]:
    """:func:`sine_error_increment` as the next state (e_x', e_y', e_s', e_c')."""
    d_x, d_y, d_s, next_c = sine_error_increment(loop, e_x, e_y, e_s)
    return e_x + d_x, e_y + d_y, e_s + d_s, next_c
