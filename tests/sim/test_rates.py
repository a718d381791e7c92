"""How the run's rates divide (cmas_sim.rates): physics, control, /clock."""

import pytest

from cmas_sim.rates import default_clock_rate, whole_ratio


@pytest.mark.parametrize(
    "rate, base, expected",
    [
        (200.0, 50.0, 4),
        (50.0, 10.0, 5),
        (50.0, 50.0, 1),
        (0.3, 0.1, 3),  # 0.3 / 0.1 is 2.9999999999999996
        (50.0, 7.0, None),
        (50.0, 100.0, None),
        (50.0, 0.0, None),
        (0.0, 10.0, None),
        (-50.0, 10.0, None),
    ],
)
def test_whole_ratio(rate, base, expected):
    assert whole_ratio(rate, base) == expected


@pytest.mark.parametrize(
    "control, clock",
    [(50.0, 10.0), (100.0, 10.0), (25.0, 25.0 / 3), (15.0, 7.5), (10.0, 10.0), (5.0, 5.0), (45.0, 9.0)],
)
def test_default_clock_rate_is_a_whole_fraction_of_the_control_rate_not_above_10_hz(control, clock):
    assert default_clock_rate(control) == pytest.approx(clock)
    assert default_clock_rate(control) <= 10.0 + 1e-12
    assert whole_ratio(control, default_clock_rate(control)) is not None
