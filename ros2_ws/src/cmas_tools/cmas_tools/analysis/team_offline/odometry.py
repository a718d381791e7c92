"""What each agent of a batch reads as its pose: the simulator's odometry noise, the heading
through a planar quaternion and unwrapped (elementwise, bit for bit as the scalar functions), and
the agent's odometry delay line."""

from __future__ import annotations

import math

import numpy as np

from cmas_common.delay_line import STAMP_SLACK_S

#: Steps of odometry noise drawn at once per run (the draws are the simulator's, in its order).
_NOISE_BLOCK = 256


class OdometryNoise:
    """The simulator's odometry noise of every run, step by step: run r draws from
    ``default_rng(seed_r)`` one ``normal(size=(robots, 3))`` per control step, as the simulator
    does (drawn in blocks of steps: the same numbers), scaled by (std, std, heading std)."""

    def __init__(self, resolved: list[tuple[int, float, float, float]], robots: int):
        self.robots = robots
        self.noisy = [r for r, (_, p, h, _) in enumerate(resolved) if p > 0 or h > 0]
        self.rngs = {r: np.random.default_rng(resolved[r][0]) for r in self.noisy}
        self.scale = {r: np.array([resolved[r][1], resolved[r][1], resolved[r][2]]) for r in self.noisy}
        self.zeros = np.zeros((len(resolved), robots, 3))
        self.block = np.zeros((0,) + self.zeros.shape)  # no step drawn yet
        self.first = 0

    def at(self, k: int) -> np.ndarray:
        if not self.noisy:
            return self.zeros
        if k - self.first >= len(self.block) or k < self.first:
            size = _NOISE_BLOCK
            block = np.zeros((size,) + self.zeros.shape)
            for r in self.noisy:
                block[:, r] = self.rngs[r].normal(size=(size, self.robots, 3)) * self.scale[r]
            self.block, self.first = block, k
        return self.block[k - self.first]


def delayed_steps(t: np.ndarray, delay: float) -> np.ndarray:
    """(n,) the step whose sample a :class:`~cmas_common.delay_line.DelayLine` of ``delay`` fed
    one sample at every instant ``t`` returns at each step: the newest stamped at or before
    t_k - delay (``STAMP_SLACK_S`` over it counts), else the first; step k itself for no delay.
    The same comparisons on the same floats as DelayLine.push (tests/tools/test_team_offline.py)."""
    steps = np.arange(len(t))
    if delay == 0:
        return steps
    due = t - delay + STAMP_SLACK_S
    return np.minimum(steps, np.maximum(np.searchsorted(t, due, side="right") - 1, 0))


class OdometryDelay:
    """Every agent's odometry delay line of a batch: at step k agent i of run r decides on the
    pose of step ``table[which[r, i], k]`` (:func:`delayed_steps` of its delay), kept in a ring of
    the last ``depth`` steps (the largest lag + 1). No delay anywhere: the poses as they are."""

    def __init__(self, t: np.ndarray, delays: list[list[float]]):
        values = np.array(delays, dtype=float)  # (runs, robots)
        self.active = bool((values > 0).any())
        if not self.active:
            return
        unique, which = np.unique(values, return_inverse=True)
        self.which = which.reshape(values.shape)
        self.table = np.stack([delayed_steps(t, d) for d in unique.tolist()])  # (delays, n)
        self.depth = int((np.arange(len(t)) - self.table).max()) + 1
        self.ring = np.empty((self.depth,) + values.shape + (3,))
        self.rows, self.robots = np.arange(values.shape[0])[:, None], np.arange(values.shape[1])[None, :]

    def seen(self, k: int, pose: np.ndarray) -> np.ndarray:
        """(runs, robots, 3) the poses the agents decide on at step k, given this step's ``pose``."""
        if not self.active:
            return pose
        self.ring[k % self.depth] = pose
        return self.ring[self.table[self.which, k] % self.depth, self.rows, self.robots]


def headings_through_quaternion(yaw: np.ndarray) -> np.ndarray:
    """:func:`cmas_common.wire.heading_through_quaternion` elementwise, bit for bit: its
    operations on arrays (a planar quaternion's x = y = 0 terms included), but ``math.atan2`` per
    element, since numpy's vectorised arctan2 differs from libm's by an ulp at 8 % of the angles
    (numpy's sin and cos agree with libm's here; tests/tools/test_team_offline.py checks both)."""
    z, w = np.sin(yaw / 2.0), np.cos(yaw / 2.0)
    num = (2.0 * (w * z + 0.0 * 0.0)).ravel().tolist()
    den = (1.0 - 2.0 * (0.0 * 0.0 + z * z)).ravel().tolist()
    return np.fromiter(map(math.atan2, num, den), dtype=float, count=len(num)).reshape(np.shape(yaw))


def remainder(x: np.ndarray, y: float) -> np.ndarray:
    """``math.remainder(x, y)`` elementwise for finite x and y > 0, bit for bit: the remainder
    of fmod is exact, and so is the step of one y back into [-y/2, y/2] (Sterbenz); a tie
    (|r| = y/2 exactly, the even quotient decides) goes to math.remainder itself."""
    r = np.fmod(x, y)
    half = 0.5 * y
    r = np.where(np.abs(r) > half, r - np.copysign(y, r), r)
    tie = np.abs(r) == half
    if tie.any():
        r[tie] = [math.remainder(v, y) for v in np.asarray(x)[tie].tolist()]
    return r
