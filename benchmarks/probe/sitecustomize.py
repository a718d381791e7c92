"""Benchmark probe (not part of cmas): on ``PYTHONPATH`` with ``CMAS_PROBE=gc-log``, every Python
process of a run loads :mod:`gc_probe`, which logs the garbage collector's pauses
(``benchmarks/bench_scale.py --ab-probe gc-log``); with ``no-tf``, :mod:`no_tf_probe` takes the
simulator's per-step ``/tf`` away, for its price. Without ``CMAS_PROBE`` it does nothing. (The
agents' wire path, once a probe here, is cmas_common.cdr's: ``--ab agent-wire``.)"""

import os

_PROBES = os.environ.get("CMAS_PROBE", "").split(",")
if "gc-log" in _PROBES:
    import gc_probe  # noqa: F401
if "no-tf" in _PROBES:
    import no_tf_probe  # noqa: F401
