"""Continuous headings (ROS-free).

Every agent (leader and followers) publishes an unwrapped heading in its state, and the consensus
of Section 5 compares such headings across laps, so the unwrapper belongs to what all agents
share, not to one role.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi), elementwise (a number or an array; a numpy array back)."""
    return (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


class HeadingUnwrapper:
    """Turns a sequence of wrapped headings into a continuous one (the consensus needs laps)."""

    def __init__(self, initial: float | None = None):
        self.value = initial

    def __call__(self, wrapped: float) -> float:
        if self.value is None:
            self.value = wrapped
        else:
            self.value += math.remainder(wrapped - self.value, 2.0 * math.pi)
        return self.value
