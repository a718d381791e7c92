"""The benchmarks' switches back to the paths a speed-up replaced (no ROS import).

``CMAS_SLOW_PATHS`` (comma-separated names) takes back, for an A/B in one command
(``benchmarks/bench_scale.py --ab NAME``), the slower way to the same results: ``runner``,
``spin``, ``gc`` (:mod:`cmas_common.runner`), ``sim-wire``, ``follower-wire``, ``agent-wire``
(:mod:`cmas_common.cdr`), ``recorder-wire`` (:mod:`cmas_tools.bag.writer`), ``agent-clock``
(:mod:`cmas_tools.launch.parameters`).
"""

from __future__ import annotations

import os

#: The environment variable of the benchmarks' switches back to the slower paths.
SLOW_PATHS = "CMAS_SLOW_PATHS"


def slow_path(name: str) -> bool:
    """Whether ``name`` is listed in ``CMAS_SLOW_PATHS``: the benchmark's switch back to the path
    a speed-up replaced, the same results by the slower way."""
    return name in os.environ.get(SLOW_PATHS, "").split(",")
