"""Metrics against hand computations."""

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
    tracking_rms,
    tracking_summary,
    window_mask,
    wrap_angle,
)

T = np.arange(5, dtype=float)  # 0, 1, 2, 3, 4 s
POSE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
REFERENCE = np.zeros((5, 3))


def test_rms_by_hand():
    # errors (ref - pose): x = 0, -1, 0, 0, -3 ; y = 0, 0, -2, 0, 0
    np.testing.assert_allclose(tracking_rms(T, POSE, REFERENCE), [math.sqrt((1 + 9) / 5), math.sqrt(4 / 5)])
    np.testing.assert_allclose(tracking_rms(T, POSE, REFERENCE, t_start=2.0), [math.sqrt(9 / 3), math.sqrt(4 / 3)])
    np.testing.assert_allclose(
        tracking_rms(T, POSE, REFERENCE, t_start=1.0, t_end=3.0), [math.sqrt(1 / 3), math.sqrt(4 / 3)]
    )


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
    assert summary["rms_x"] == pytest.approx(math.sqrt(2.0))
    assert summary["after_transient_from"] == 2.0
    assert summary["rms_x_after_transient"] == pytest.approx(math.sqrt(3.0))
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
        (lambda: settling_time(T, np.ones(5), 0.0), "threshold: expected a positive number"),
        (lambda: consensus_error(np.ones(3), np.ones((4, 2))), "followers: expected shape"),
    ],
)
def test_bad_input_is_refused(call, message):
    with pytest.raises(ValueError) as caught:
        call()
    assert message in str(caught.value)
