"""DelayLine: a sample is seen ``delay`` later; the first one is held until then."""

from __future__ import annotations

import pytest

from cmas_common.delay_line import DelayLine


def test_a_sample_is_seen_delay_seconds_later_and_the_first_is_held():
    line = DelayLine(0.06)
    seen = [line.push(k * 0.02, k) for k in range(10)]
    assert seen == [0, 0, 0, 0, 1, 2, 3, 4, 5, 6], "3 steps of 20 ms late; the first reading held before"


def test_no_delay_is_the_value_itself():
    line = DelayLine(0.0)
    assert [line.push(t, t) for t in (0.0, 0.5, 0.7)] == [0.0, 0.5, 0.7]


def test_uneven_sampling_shows_the_newest_sample_old_enough():
    line = DelayLine(1.0)
    assert [line.push(t, t) for t in (0.0, 0.3, 1.2, 1.31, 5.0)] == [0.0, 0.0, 0.0, 0.3, 1.31]


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "1", True])
def test_a_bad_delay_is_refused(bad):
    with pytest.raises(ValueError, match="delay: expected a number of seconds >= 0"):
        DelayLine(bad)


def test_samples_out_of_order_are_refused():
    line = DelayLine(0.1)
    line.push(1.0, "a")
    with pytest.raises(ValueError, match="time order"):
        line.push(0.5, "b")
