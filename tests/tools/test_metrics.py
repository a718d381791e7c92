"""Metrics against hand computations; the RMS is over time (trapezoid), not over samples."""

import math

import numpy as np
import pytest

from cmas_tools.analysis.metrics import (
    consensus_error,
    consensus_settling_times,
    control_energy,
    final_consensus_error,
    peak_abs,
    resample,
    settling_time,
    time_rms,
    tracking_rms,
    tracking_summary,
    window_mask,
    wrap_angle,
)

T = np.arange(5, dtype=float)  # 0, 1, 2, 3, 4 s
POSE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
REFERENCE = np.zeros((5, 3))


def test_rms_by_hand():
    # errors (ref - pose): x = 0, -1, 0, 0, -3 ; y = 0, 0, -2, 0, 0. Squares integrated by the
    # trapezoid rule, 1 s apart: x (0+1)/2 + (1+0)/2 + 0 + (0+9)/2 = 5.5, y (0+4)/2 + (4+0)/2 = 4.
    np.testing.assert_allclose(tracking_rms(T, POSE, REFERENCE), [math.sqrt(5.5 / 4), math.sqrt(4 / 4)])
    np.testing.assert_allclose(tracking_rms(T, POSE, REFERENCE, t_start=2.0), [math.sqrt(4.5 / 2), math.sqrt(2 / 2)])
    np.testing.assert_allclose(
        tracking_rms(T, POSE, REFERENCE, t_start=1.0, t_end=3.0), [math.sqrt(0.5 / 2), math.sqrt(4 / 2)]
    )
    np.testing.assert_allclose(tracking_rms(T, POSE, REFERENCE, t_start=4.0), [3.0, 0.0])  # one instant


def test_time_rms_does_not_depend_on_where_the_samples_fall():
    """A sine over whole periods has RMS 1/sqrt(2) however it is sampled; the sample RMS of a
    record sampled densely in its first part is not."""
    even = np.linspace(0.0, 4.0, 4001)
    dense_start = np.concatenate([np.linspace(0.0, 0.125, 10001), np.linspace(0.126, 4.0, 3875)])
    for t in (even, dense_start):
        np.testing.assert_allclose(time_rms(t, np.sin(2 * math.pi * t)), 1 / math.sqrt(2), rtol=1e-5)
    assert abs(float(np.sqrt(np.mean(np.sin(2 * math.pi * dense_start) ** 2))) - 1 / math.sqrt(2)) > 1e-3
    columns = time_rms(even, np.column_stack([np.sin(2 * math.pi * even), 2 * np.ones_like(even)]))
    np.testing.assert_allclose(columns, [1 / math.sqrt(2), 2.0], rtol=1e-5)


def test_a_start_up_transient_weighs_its_duration_not_its_first_sample():
    """2 exp(-t) over one lap at 50 Hz: the time RMS is sqrt(2 (1 - exp(-2 T)) / T) to the
    trapezoid's accuracy; the sample RMS gives the 2 m first sample a whole 20 ms."""
    t = np.arange(3142) / 50.0
    error = np.column_stack([2.0 * np.exp(-t), np.zeros_like(t)])
    span = t[-1]
    exact = math.sqrt(2.0 * (1.0 - math.exp(-2.0 * span)) / span)
    got = tracking_rms(t, error, np.zeros_like(error))
    assert got[0] == pytest.approx(exact, rel=1e-4) and got[1] == 0.0
    assert math.sqrt(np.mean(error[:, 0] ** 2)) > exact * 1.005  # what the sample mean reported


def test_window_is_closed_and_refuses_empty():
    np.testing.assert_array_equal(window_mask(T, 1.0, 3.0), [False, True, True, True, False])
    with pytest.raises(ValueError, match="holds no samples"):
        window_mask(T, 4.5, 6.0)


def test_settling_time():
    signal = np.array([5.0, 0.1, 2.0, 0.5, 0.2])
    assert settling_time(T, signal, 1.0) == 3.0
    assert settling_time(T, signal, 10.0) == 0.0
    assert settling_time(T, signal, 0.15) == math.inf
    assert settling_time(T, -signal, 1.0) == 3.0  # magnitude
    vectors = np.column_stack([signal, np.zeros(5)])
    vectors[1, 1] = 3.0  # the norm counts both components
    assert settling_time(T, vectors, 2.5) == 2.0


def test_settling_time_of_an_exponential_decay():
    t = np.linspace(0.0, 10.0, 10001)
    assert settling_time(t, 2.0 * np.exp(-t), 0.02) == pytest.approx(math.log(100), abs=1e-3)


def test_peaks_and_zero_order_hold_energy():
    v = np.array([1.0, -2.0, 0.5, 0.0, 9.0])
    omega = np.array([0.0, 1.0, -3.0, 1.0, 9.0])
    assert peak_abs(v) == 9.0 and peak_abs(omega) == 9.0
    # held commands: the last sample opens no interval
    assert control_energy(T, v, omega) == pytest.approx(1 + 5 + 9.25 + 1)
    irregular = np.array([0.0, 0.5, 2.0, 2.5, 3.0])
    assert control_energy(irregular, v, omega) == pytest.approx(1 * 0.5 + 5 * 1.5 + 9.25 * 0.5 + 1 * 0.5)
    assert control_energy(T, v, omega, t_start=1.0, t_end=3.0) == pytest.approx(5 + 9.25)


def test_summary_uses_second_half_by_default():
    command = np.column_stack([np.ones(5), -2 * np.ones(5)])
    summary = tracking_summary(T, POSE, REFERENCE, command, settle_threshold=0.5)
    assert summary["rms_x"] == pytest.approx(math.sqrt(5.5 / 4))
    assert summary["after_transient_from"] == 2.0
    assert summary["rms_x_after_transient"] == pytest.approx(1.5)
    assert summary["settling_time"] is None
    assert summary["peak_v"] == 1.0 and summary["peak_omega"] == 2.0
    assert summary["control_energy"] == pytest.approx(4 * 5.0)


def test_consensus_errors_wrap_headings():
    leader = np.array([0.0, 3.0, 6.0])
    followers = np.column_stack([[0.5, 3.0, 6.0 + 2 * math.pi + 0.1], [0.0, 0.0, 6.0]])
    np.testing.assert_allclose(consensus_error(leader, followers), [[0.5, 0.0], [0.0, -3.0], [2 * math.pi + 0.1, 0.0]])
    np.testing.assert_allclose(consensus_error(leader, followers, angular=True)[2], [0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(final_consensus_error(leader, followers, angular=True), [0.1, 0.0], atol=1e-12)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)


def test_consensus_settling_per_follower():
    t = np.arange(4.0)
    leader = np.full(4, 0.2)
    followers = np.column_stack([[0.0, 0.1, 0.19, 0.2], [0.2, 0.2, 0.2, 0.5]])
    np.testing.assert_allclose(consensus_settling_times(t, leader, followers, 0.05), [2.0, math.inf])


def test_resample_linear_and_angular():
    source_t = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(resample([0.5, 1.5], source_t, [0.0, 2.0, 6.0]), [1.0, 4.0])
    wrapped = wrap_angle(np.array([3.0, 3.0 + 0.2, 3.0 + 0.4]))  # crosses +pi
    np.testing.assert_allclose(resample([0.5], source_t, wrapped, angular=True), [3.1])
    with pytest.raises(ValueError, match="leaves the source span"):
        resample([2.5], source_t, [0.0, 1.0, 2.0])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: tracking_rms(T, POSE[:3], REFERENCE), "position: expected 5 samples"),
        (lambda: tracking_rms(T, POSE[:, 0], REFERENCE), "position: expected shape"),
        (lambda: tracking_rms(T[::-1], POSE, REFERENCE), "t: expected finite, non-decreasing"),
        (lambda: time_rms(T, np.ones(4)), "values: expected 5 samples"),
        (lambda: time_rms(T, np.ones(5), t_start=4.5), "holds no samples"),
        (lambda: settling_time(T, np.ones(5), 0.0), "threshold: expected a positive number"),
        (lambda: consensus_error(np.ones(3), np.ones((4, 2))), "followers: expected shape"),
    ],
)
def test_bad_input_is_refused(call, message):
    with pytest.raises(ValueError) as caught:
        call()
    assert message in str(caught.value)
