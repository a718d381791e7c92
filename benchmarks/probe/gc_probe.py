"""Benchmark probe: the garbage collector's pauses in a node process (``CMAS_PROBE=gc-log``).

Times every collection (``gc.callbacks``) and, at exit, prints per generation the count, the total
and the longest pause (ms) and how many pauses exceeded 10 ms to stderr (the node's log), as
``gc-probe: ...``, and when each of those came. Wall time of the collections only; it changes nothing else.
"""

from __future__ import annotations

import atexit
import gc
import sys
import time

_started: list[float] = []
_born = time.monotonic()
_long: list[tuple[float, int, float]] = []  # (s since the process began, generation, pause s) over 10 ms
_stats = {g: [0, 0.0, 0.0, 0] for g in range(3)}  # count, total s, longest s, over 10 ms


def _callback(phase: str, info: dict) -> None:
    if phase == "start":
        _started.append(time.perf_counter())
    elif _started:
        pause = time.perf_counter() - _started.pop()
        s = _stats[info["generation"]]
        s[0] += 1
        s[1] += pause
        s[2] = max(s[2], pause)
        s[3] += pause > 0.010
        if pause > 0.010:
            _long.append((time.monotonic() - _born, info["generation"], pause))


def _report() -> None:
    parts = [
        f"gen{g}: {c} collections, {1e3 * t:.1f} ms in all, longest {1e3 * m:.1f} ms, {o} over 10 ms"
        for g, (c, t, m, o) in _stats.items()
    ]
    print("gc-probe: " + "; ".join(parts), file=sys.stderr, flush=True)
    when = ", ".join(f"gen{g} {1e3 * p:.1f} ms at {t:.1f} s" for t, g, p in _long)
    print(f"gc-probe: over 10 ms: {when or 'none'} (s after the process began)", file=sys.stderr, flush=True)


gc.callbacks.append(_callback)
atexit.register(_report)
