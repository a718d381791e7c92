"""Tracking and consensus metrics on plain numpy arrays (ROS-free).

Pure functions of sampled signals, shared by the offline simulator, the run summary and the
report tool (which feeds them arrays read from a bag). Conventions:

- Time ``t`` is a 1-D non-decreasing array of sample instants, s; signals have one row per
  sample.
- RMS is the RMS **over time** (:func:`time_rms`): sqrt of the trapezoid integral of the squared
  signal over the window, divided by the window's span, so every second weighs the same however
  the samples fall. The plain sample RMS (:func:`rms`) gives the first and last sample of a
  uniform record a full sample's weight instead of half, which overweights a start-up transient
  (the paper scenario under Kanayama at (10, 64, 16): y 0.0595 m as a sample RMS, 0.0537 m over
  time). Every tracking figure (offline, run metrics, report, compare) comes from
  :func:`tracking_rms`, hence from :func:`time_rms`.
- A window is the closed interval [t_start, t_end]; ``None`` means the run's first/last sample.
- Settling time is the first sample instant after which the signal's magnitude stays below the
  threshold for the rest of the record; ``math.inf`` if the last sample is not below it.
- Control energy integrates v^2 + omega^2 for a zero-order-held command: each sample's command
  counts over the interval until the next sample (a left Riemann sum, exact for a held command).
- Headings are compared as angles: consensus heading errors are wrapped to [-pi, pi).
"""

from __future__ import annotations

import math

import numpy as np

from cmas_common.angles import wrap_angle

__all__ = [
    "consensus_error",
    "consensus_settling_times",
    "control_energy",
    "final_consensus_error",
    "peak_abs",
    "resample",
    "settling_time",
    "time_rms",
    "tracking_rms",
    "tracking_summary",
    "window_mask",
    "wrap_angle",
]


def window_mask(t: np.ndarray, t_start: float | None = None, t_end: float | None = None) -> np.ndarray:
    """Boolean mask of the samples with t_start <= t <= t_end; refuses an empty window."""
    t = _times(t)
    lo = t[0] if t_start is None else t_start
    hi = t[-1] if t_end is None else t_end
    mask = (t >= lo) & (t <= hi)
    if not np.any(mask):
        raise ValueError(f"window [{lo}, {hi}] s holds no samples (data span [{t[0]}, {t[-1]}] s)")
    return mask


def time_rms(t, values, t_start: float | None = None, t_end: float | None = None) -> np.ndarray:
    """RMS over time of ``values`` (n,) or (n, k) sampled at ``t`` (n,), over a window.

    sqrt(integral of values^2 dt / span), the integral by the trapezoid rule over the window's
    samples and span = last - first sample time in the window. A window of one instant gives
    that instant's magnitude. Shape: () for (n,) values, (k,) for (n, k).
    """
    t = _times(t)
    values = _rows(t, values, "values")
    mask = window_mask(t, t_start, t_end)
    tw, squares = t[mask], values[mask] ** 2
    span = tw[-1] - tw[0]
    if span == 0:
        return np.sqrt(np.mean(squares, axis=0))
    steps = np.diff(tw).reshape((-1,) + (1,) * (squares.ndim - 1))
    integral = np.sum(0.5 * (squares[1:] + squares[:-1]) * steps, axis=0)
    return np.sqrt(integral / span)


def tracking_rms(
    t, position, reference_position, t_start: float | None = None, t_end: float | None = None
) -> np.ndarray:
    """RMS over time (:func:`time_rms`) of the world-frame position error in x and in y over a window.

    Parameters
    ----------
    t : (n,) sample times.
    position, reference_position : (n, >=2) robot and reference; columns 0, 1 are x, y (a pose
        array (n, 3) is fine).

    Returns
    -------
    array([rms_x, rms_y]), m.
    """
    position = _rows(t, position, "position", min_columns=2)
    reference_position = _rows(t, reference_position, "reference_position", min_columns=2)
    return time_rms(t, reference_position[:, :2] - position[:, :2], t_start, t_end)


def settling_time(t, signal, threshold: float) -> float:
    """First sample time after which |signal| stays below ``threshold`` (``inf`` if never).

    ``signal`` is (n,) or (n, k); for (n, k) its row-wise Euclidean norm is used (e.g. the
    position error vector).
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold: expected a positive number, got {threshold!r}")
    t = _times(t)
    signal = np.asarray(signal, dtype=float)
    if len(signal) != len(t):
        raise ValueError(f"signal: expected {len(t)} samples, got {len(signal)}")
    magnitude = np.abs(signal) if signal.ndim == 1 else np.linalg.norm(signal, axis=1)
    above = np.nonzero(~(magnitude < threshold))[0]
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def peak_abs(values) -> float:
    """Largest magnitude of a signal."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise ValueError("peak_abs: no samples")
    return float(np.max(np.abs(values)))


def control_energy(t, v, omega, t_start: float | None = None, t_end: float | None = None) -> float:
    """Integral of v^2 + omega^2 over a window, each command held until the next sample.

    Mixed units (m^2/s + rad^2/s), as is customary for this figure.
    """
    t = _times(t)
    v = _rows(t, v, "v")
    omega = _rows(t, omega, "omega")
    mask = window_mask(t, t_start, t_end)
    tw, vw, ww = t[mask], v[mask], omega[mask]
    return float(np.sum((vw[:-1] ** 2 + ww[:-1] ** 2) * np.diff(tw)))


def tracking_summary(
    t, pose, reference, command, after_transient_from: float | None = None, settle_threshold: float = 0.05
) -> dict:
    """The standard tracking figures of one run, as a JSON-friendly dictionary.

    Parameters
    ----------
    t : (n,) sample times.
    pose, reference : (n, >=2) robot and reference positions (x, y first).
    command : (n, 2) (v, omega) as sent to the robot.
    after_transient_from : start of the "after transient" window; by default the middle of the
        record (for a one-lap run: the second half-lap).
    settle_threshold : m, for the settling time of the position error norm.

    Returns
    -------
    dict with rms_x, rms_y (whole record, RMS over time), rms_x_after_transient, rms_y_after_transient,
    after_transient_from, settling_time (None if the error never settles), settle_threshold,
    peak_v, peak_omega, control_energy.
    """
    t = _times(t)
    pose = _rows(t, pose, "pose", min_columns=2)
    reference = _rows(t, reference, "reference", min_columns=2)
    command = _rows(t, command, "command", min_columns=2)
    if after_transient_from is None:
        after_transient_from = float(t[0] + 0.5 * (t[-1] - t[0]))
    whole = tracking_rms(t, pose, reference)
    late = tracking_rms(t, pose, reference, t_start=after_transient_from)
    settle = settling_time(t, reference[:, :2] - pose[:, :2], settle_threshold)
    return {
        "rms_x": float(whole[0]),
        "rms_y": float(whole[1]),
        "rms_x_after_transient": float(late[0]),
        "rms_y_after_transient": float(late[1]),
        "after_transient_from": float(after_transient_from),
        "settling_time": None if math.isinf(settle) else settle,
        "settle_threshold": float(settle_threshold),
        "peak_v": peak_abs(command[:, 0]),
        "peak_omega": peak_abs(command[:, 1]),
        "control_energy": control_energy(t, command[:, 0], command[:, 1]),
    }


# -- consensus ------------------------------------------------------------------------------


def consensus_error(leader, followers, angular: bool = False) -> np.ndarray:
    """Follower minus leader at every sample: (n, m) for leader (n,) and followers (n, m).

    With ``angular`` the differences are wrapped to [-pi, pi) (headings).
    """
    leader = np.asarray(leader, dtype=float)
    followers = np.asarray(followers, dtype=float)
    if followers.ndim == 1:
        followers = followers[:, None]
    if leader.ndim != 1 or followers.ndim != 2 or len(followers) != len(leader):
        raise ValueError(
            f"followers: expected shape ({len(leader)}, m) against a leader of "
            f"shape ({len(leader)},), got {followers.shape} and {leader.shape}"
        )
    difference = followers - leader[:, None]
    return wrap_angle(difference) if angular else difference


def final_consensus_error(leader, followers, angular: bool = False) -> np.ndarray:
    """|follower - leader| at the last sample, one value per follower: shape (m,)."""
    return np.abs(consensus_error(leader, followers, angular)[-1])


def consensus_settling_times(t, leader, followers, threshold: float, angular: bool = False) -> np.ndarray:
    """Settling time of each follower's |follower - leader| below ``threshold``: shape (m,)."""
    errors = consensus_error(leader, followers, angular)
    return np.array([settling_time(t, errors[:, j], threshold) for j in range(errors.shape[1])])


def resample(t_target, t_source, values, angular: bool = False) -> np.ndarray:
    """Linear interpolation of ``values`` (n,) or (n, k) sampled at ``t_source`` onto ``t_target``.

    For bag data whose topics are stamped at different instants. With ``angular`` the values are
    unwrapped before interpolation (the result is then unwrapped too). Targets outside the
    source span are refused rather than extrapolated.
    """
    t_source = _times(t_source)
    t_target = np.asarray(t_target, dtype=float)
    values = _rows(t_source, values, "values")
    if t_target.size and (t_target.min() < t_source[0] or t_target.max() > t_source[-1]):
        raise ValueError(
            f"t_target: [{t_target.min()}, {t_target.max()}] s leaves the source span [{t_source[0]}, {t_source[-1]}] s"
        )
    if angular:
        values = np.unwrap(values, axis=0)
    if values.ndim == 1:
        return np.interp(t_target, t_source, values)
    return np.column_stack([np.interp(t_target, t_source, values[:, j]) for j in range(values.shape[1])])


# -- input checks -------------------------------------------------------------------------------


def _times(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) == 0:
        raise ValueError(f"t: expected a non-empty 1-D array of times, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError("t: expected finite, non-decreasing times")
    return t


def _rows(t, values, name: str, min_columns: int | None = None) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if len(values) != len(t):
        raise ValueError(f"{name}: expected {len(t)} samples (one per time), got {len(values)}")
    if min_columns is not None and (values.ndim != 2 or values.shape[1] < min_columns):
        raise ValueError(f"{name}: expected shape (n, >={min_columns}), got {values.shape}")
    return values
