"""Outward-rounded interval arithmetic and first-order interval jets, vectorised (numpy only).

``Interval(lo, hi)`` holds arrays of lower and upper bounds (any shape, broadcast like numpy).
Every operation rounds outward: the exact result of a basic operation lies within half an ulp of
the float numpy returns, so each computed bound is moved one ulp outward (``np.nextafter``); the
library functions (sin, cos, sqrt) are trusted to within one ulp and moved four. An interval
therefore encloses the exact real value of the expression for every real input in the input
intervals.

``Jet(value, derivative)`` is an interval value (n,) with interval partial derivatives (n, m)
with respect to m independent variables: forward-mode differentiation in interval arithmetic.
Over a box X its ``derivative`` encloses every (Clarke generalised) Jacobian of the expression on
X; the saturation (:func:`clip`) gets the derivative 1 inside, 0 outside and [0, 1] across a
limit, which is its Clarke derivative, so the mean value inclusion
f(x) - f(c) in J(X) (x - c) holds for the Lipschitz expressions built here.

The module-level functions (:func:`sin`, :func:`cos`, :func:`sqrt`, :func:`sqr`, :func:`clip`,
:func:`remainder`) take floats and numpy arrays too, so one expression evaluates a point
simulation, an interval enclosure or a jet.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Interval", "Jet", "sin", "cos", "sqrt", "sqr", "clip", "remainder", "point", "enclose"]

_INF = np.inf
_LIBM_RELATIVE = 4.0 * np.finfo(float).eps  # four ulps: trusted accuracy of sin, cos, sqrt


def _down(x: Any) -> np.ndarray:
    return np.nextafter(x, -_INF)


def _up(x: Any) -> np.ndarray:
    return np.nextafter(x, _INF)


def _libm_down(x: np.ndarray) -> np.ndarray:
    return _down(x - np.abs(x) * _LIBM_RELATIVE - 1e-300)


def _libm_up(x: np.ndarray) -> np.ndarray:
    return _up(x + np.abs(x) * _LIBM_RELATIVE + 1e-300)


class Interval:
    """Arrays of closed intervals [lo, hi], outward rounded (module docstring)."""

    __slots__ = ("lo", "hi")
    __array_ufunc__ = None  # numpy on the left defers to these operators

    def __init__(self, lo: Any, hi: Any = None):
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    # -- structure -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        return np.broadcast_shapes(self.lo.shape, self.hi.shape)

    def __getitem__(self, index: Any) -> Interval:
        return Interval(np.broadcast_to(self.lo, self.shape)[index], np.broadcast_to(self.hi, self.shape)[index])

    def __repr__(self) -> str:
        return f"Interval({self.lo!r}, {self.hi!r})"

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def rad(self) -> np.ndarray:
        """An upper bound of the radius (hi - lo) / 2."""
        return _up(_up(self.hi - self.lo) * 0.5)

    @property
    def mag(self) -> np.ndarray:
        """max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    @property
    def mig(self) -> np.ndarray:
        """min |x| over the interval."""
        return np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(np.abs(self.lo), np.abs(self.hi)))

    def contains(self, x: Any) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return (self.lo <= x) & (x <= self.hi)

    def subset_of(self, other: Interval) -> np.ndarray:
        return (other.lo <= self.lo) & (self.hi <= other.hi)

    # -- arithmetic ------------------------------------------------------------------------
    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __add__(self, other: Any) -> Any:
        if isinstance(other, Jet):
            return NotImplemented
        o = enclose(other)
        return Interval(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __sub__(self, other: Any) -> Any:
        if isinstance(other, Jet):
            return NotImplemented
        o = enclose(other)
        return Interval(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, other: Any) -> Interval:
        return enclose(other) - self

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Jet):
            return NotImplemented
        o = enclose(other)
        with np.errstate(invalid="ignore"):  # 0 * inf: handled below
            products = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        lo = np.minimum(np.minimum(products[0], products[1]), np.minimum(products[2], products[3]))
        hi = np.maximum(np.maximum(products[0], products[1]), np.maximum(products[2], products[3]))
        # 0 * inf is nan: a product with an unbounded factor is unbounded
        lo = np.where(np.isnan(lo), -_INF, lo)
        hi = np.where(np.isnan(hi), _INF, hi)
        return Interval(_down(lo), _up(hi))

    __rmul__ = __mul__

    def reciprocal(self) -> Interval:
        """1 / x; the whole real line for an interval holding 0."""
        holds_zero = (self.lo <= 0) & (self.hi >= 0)
        with np.errstate(divide="ignore"):
            lo = np.where(holds_zero, -_INF, _down(1.0 / self.hi))
            hi = np.where(holds_zero, _INF, _up(1.0 / self.lo))
        return Interval(lo, hi)

    def __truediv__(self, other: Any) -> Any:
        if isinstance(other, Jet):
            return NotImplemented
        return self * enclose(other).reciprocal()

    def __rtruediv__(self, other: Any) -> Interval:
        return enclose(other) * self.reciprocal()

    # -- functions -------------------------------------------------------------------------
    def sqr(self) -> Interval:
        lo2, hi2 = self.lo * self.lo, self.hi * self.hi
        upper = _up(np.maximum(lo2, hi2))
        lower = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, _down(np.minimum(lo2, hi2)))
        return Interval(lower, upper)

    def sqrt(self) -> Interval:
        lo = np.where(self.lo > 0, _libm_down(np.sqrt(np.maximum(self.lo, 0.0))), 0.0)
        hi = np.where(self.hi >= 0, _libm_up(np.sqrt(np.maximum(self.hi, 0.0))), np.nan)
        return Interval(np.maximum(lo, 0.0), np.where(self.lo < 0, np.nan, hi))

    def cos(self) -> Interval:
        return _trig_interval(self.lo, self.hi, np.cos, self.lo, self.hi)

    def sin(self) -> Interval:
        # sin x = cos(x - pi/2): its extrema are cos's, shifted (pi/2 is not a float: enclosed)
        shifted_lo, shifted_hi = _down(self.lo - _up(np.pi / 2)), _up(self.hi - _down(np.pi / 2))
        return _trig_interval(self.lo, self.hi, np.sin, shifted_lo, shifted_hi)

    def clip(self, low: float, high: float) -> Interval:
        return Interval(np.clip(self.lo, low, high), np.clip(self.hi, low, high))

    def hull(self, other: Interval) -> Interval:
        return Interval(np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))


def _trig_interval(lo: np.ndarray, hi: np.ndarray, function, cos_lo: np.ndarray, cos_hi: np.ndarray) -> Interval:
    """``function`` (cos or sin) over [lo, hi]: its end values, and 1 or -1 where the interval
    [cos_lo, cos_hi] (the argument as cos sees it, cos_lo <= x - shift <= cos_hi) holds an even or
    odd multiple of pi (decided on an outward-rounded k pi; a doubtful one counts as inside)."""
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    c_lo, c_hi = function(lo), function(hi)
    lo, hi = np.broadcast_arrays(np.asarray(cos_lo, dtype=float), np.asarray(cos_hi, dtype=float))
    low = _libm_down(np.minimum(c_lo, c_hi))
    high = _libm_up(np.maximum(c_lo, c_hi))
    pi_lo, pi_hi = _down(np.pi), _up(3.141592653589793 + 1.2246467991473532e-16)
    k_first = np.floor(lo / pi_hi) - 1.0
    k_last = np.ceil(hi / pi_lo) + 1.0
    wide = (k_last - k_first) > 8  # an interval of several periods: [-1, 1]
    has_max = np.zeros(lo.shape, dtype=bool)
    has_min = np.zeros(lo.shape, dtype=bool)
    k = k_first.copy()
    for _ in range(9):
        multiple_hi = np.maximum(k * pi_lo, k * pi_hi)
        multiple_lo = np.minimum(k * pi_lo, k * pi_hi)
        inside = (multiple_hi >= lo) & (multiple_lo <= hi) & (k <= k_last)
        even = np.mod(k, 2.0) == 0.0
        has_max |= inside & even
        has_min |= inside & ~even
        k = k + 1.0
    high = np.where(has_max | wide, 1.0, np.minimum(high, 1.0))
    low = np.where(has_min | wide, -1.0, np.maximum(low, -1.0))
    finite = np.isfinite(lo) & np.isfinite(hi)
    return Interval(np.where(finite, low, -1.0), np.where(finite, high, 1.0))


def enclose(x: Any) -> Interval:
    """``x`` as an Interval (a float or array: a point interval, exact)."""
    return x if isinstance(x, Interval) else Interval(x)


def point(x: float) -> Interval:
    """The tightest interval around the real number a float literal such as 0.1 stands for: the
    float and its neighbours (the float is within half an ulp of the real number)."""
    value = np.asarray(x, dtype=float)
    return Interval(_down(value), _up(value))


class Jet:
    """Interval value (n,) and interval partial derivatives (n, m): see the module docstring."""

    __slots__ = ("value", "derivative")
    __array_ufunc__ = None

    def __init__(self, value: Interval, derivative: Interval):
        self.value = value
        self.derivative = derivative

    @classmethod
    def variables(cls, box: Interval) -> list[Jet]:
        """The m independent variables of a box of shape (n, m): jet k has derivative e_k."""
        n, m = box.shape
        out = []
        for k in range(m):
            d = np.zeros((n, m))
            d[:, k] = 1.0
            out.append(cls(box[:, k], Interval(d)))
        return out

    def _scaled(self, factor: Interval) -> Interval:
        return Interval(factor.lo[..., None], factor.hi[..., None]) * self.derivative

    def __neg__(self) -> Jet:
        return Jet(-self.value, -self.derivative)

    def __add__(self, other: Any) -> Jet:
        if isinstance(other, Jet):
            return Jet(self.value + other.value, self.derivative + other.derivative)
        return Jet(self.value + other, self.derivative)

    __radd__ = __add__

    def __sub__(self, other: Any) -> Jet:
        if isinstance(other, Jet):
            return Jet(self.value - other.value, self.derivative - other.derivative)
        return Jet(self.value - other, self.derivative)

    def __rsub__(self, other: Any) -> Jet:
        return Jet(other - self.value, -self.derivative)

    def __mul__(self, other: Any) -> Jet:
        if isinstance(other, Jet):
            return Jet(self.value * other.value, other._scaled(self.value) + self._scaled(other.value))
        o = enclose(other)
        return Jet(self.value * o, self._scaled(o * np.ones(self.value.shape)))

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Jet:
        if isinstance(other, Jet):
            return self * other.reciprocal()
        return self * enclose(other).reciprocal()

    def __rtruediv__(self, other: Any) -> Jet:
        return self.reciprocal() * other

    def reciprocal(self) -> Jet:
        r = self.value.reciprocal()
        return Jet(r, self._scaled(-(r.sqr())))

    def sqr(self) -> Jet:
        return Jet(self.value.sqr(), self._scaled(2.0 * self.value))

    def sqrt(self) -> Jet:
        root = self.value.sqrt()
        return Jet(root, self._scaled((2.0 * root).reciprocal()))

    def sin(self) -> Jet:
        return Jet(self.value.sin(), self._scaled(self.value.cos()))

    def cos(self) -> Jet:
        return Jet(self.value.cos(), self._scaled(-self.value.sin()))

    def clip(self, low: float, high: float) -> Jet:
        v = self.value
        inside = (v.lo > low) & (v.hi < high)
        outside = (v.hi < low) | (v.lo > high)
        slope = Interval(np.where(inside, 1.0, 0.0), np.where(outside, 0.0, 1.0))
        return Jet(v.clip(low, high), self._scaled(slope))


def _dispatch(name: str, x: Any, *args: Any) -> Any:
    if isinstance(x, (Interval, Jet)):
        return getattr(x, name)(*args)
    return None


def sin(x: Any) -> Any:
    out = _dispatch("sin", x)
    return np.sin(x) if out is None else out


def cos(x: Any) -> Any:
    out = _dispatch("cos", x)
    return np.cos(x) if out is None else out


def sqrt(x: Any) -> Any:
    out = _dispatch("sqrt", x)
    return np.sqrt(x) if out is None else out


def sqr(x: Any) -> Any:
    out = _dispatch("sqr", x)
    return x * x if out is None else out


def clip(x: Any, low: float | None, high: float | None) -> Any:
    """x saturated to [low, high] (None: no bound)."""
    low = -_INF if low is None else low
    high = _INF if high is None else high
    out = _dispatch("clip", x, low, high)
    return np.clip(x, low, high) if out is None else out


def remainder(x: Any, power: int, coefficient: float) -> Any:
    """A Taylor remainder r(x) known only by |r(x)| <= c |x|^k and |r'(x)| <= c k |x|^(k-1):
    0 for a float (the point path evaluates the function itself), the interval of those bounds
    for an Interval, and a jet with that value and derivative for a Jet."""
    if isinstance(x, Jet):
        size = np.power(_up(x.value.mag), power) * coefficient
        slope = np.power(_up(x.value.mag), power - 1) * coefficient * power
        bound, slope_bound = _up(_up(size)), _up(_up(slope))
        return Jet(Interval(-bound, bound), x._scaled(Interval(-slope_bound, slope_bound)))
    if isinstance(x, Interval):
        bound = _up(_up(np.power(_up(x.mag), power) * coefficient))
        return Interval(-bound, bound)
    return 0.0
