"""A measurement seen late: what a robot whose own sensing is delayed reads (ROS-free).

``DelayLine(delay)`` holds timestamped samples; ``push(t, value)`` returns the sample a sensor
delayed by ``delay`` s shows at ``t``: the newest one stamped at or before ``t - delay``, or the
first one while less than ``delay`` has passed since it (the robot holds its first reading). With
``delay`` 0 it returns ``value`` itself. Used for the odometry delay impairment: a follower whose
own heading reaches its controller late (the case with a finite delay margin, docs/robustness.md).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

__all__ = ["DelayLine"]

#: stamps within this of ``t - delay`` count as due (stamps are whole nanoseconds, times floats)
STAMP_SLACK_S = 1e-9


class DelayLine:
    def __init__(self, delay: float):
        if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not math.isfinite(delay) or delay < 0:
            raise ValueError(f"delay: expected a number of seconds >= 0, got {delay!r}")
        self.delay = float(delay)
        self._samples: deque[tuple[float, Any]] = deque()

    def push(self, t: float, value: Any) -> Any:
        """Add the sample ``value`` taken at ``t`` (non-decreasing); return what is seen at ``t``."""
        if self.delay == 0:
            return value
        if self._samples and t < self._samples[-1][0]:
            raise ValueError(f"t: samples must come in time order, got {t} after {self._samples[-1][0]}")
        self._samples.append((t, value))
        due = t - self.delay + STAMP_SLACK_S
        while len(self._samples) > 1 and self._samples[1][0] <= due:
            self._samples.popleft()
        return self._samples[0][1]
