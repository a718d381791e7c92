"""The rates of a run and how they divide (ROS-free): physics steps, control steps, /clock.

The simulator integrates at the physics rate, publishes odometry at the control rate (every
k-th physics step) and /clock with every k-th odometry, so each rate must be the next one's
whole multiple. The scenario reader, the simulator node and the offline simulator all ask here.
"""

from __future__ import annotations

import math

#: /clock's default ceiling (Hz), see default_clock_rate. Every cmas agent takes the time of a
#: decision from the stamp of the message it answers (odometry, neighbours' states), never from
#: its node clock, so a slower /clock costs the control nothing, and it spares every node under
#: use_sim_time a wake-up in most control steps (docs/benchmarks.md measures it). Gazebo
#: Classic's gazebo_ros_init publishes /clock at 10 Hz by default too.
DEFAULT_CLOCK_RATE = 10.0


def whole_ratio(rate: float, base: float) -> int | None:
    """``rate / base`` if it is a whole number of at least 1 (within rounding), else None."""
    if not (rate > 0 and base > 0):
        return None
    ratio = rate / base
    k = round(ratio)
    return int(k) if k >= 1 and abs(ratio - k) <= 1e-9 else None


def default_clock_rate(control_rate: float) -> float:
    """The highest rate not above DEFAULT_CLOCK_RATE at which /clock can go out with every k-th
    odometry: control_rate / ceil(control_rate / DEFAULT_CLOCK_RATE) (10 Hz at 50 Hz control)."""
    return control_rate / max(1, math.ceil(control_rate / DEFAULT_CLOCK_RATE - 1e-9))
