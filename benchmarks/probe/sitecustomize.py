"""Benchmark probe (not part of cmas): on ``PYTHONPATH`` with ``CMAS_PROBE=agent-wire``, every
Python process of a run loads :mod:`agent_wire_probe`, which puts the agents on the wire path
(``benchmarks/bench_scale.py --ab-probe agent-wire``); with ``gc-log``, :mod:`gc_probe` logs the
garbage collector's pauses. Without ``CMAS_PROBE`` it does nothing."""

import os

_PROBES = os.environ.get("CMAS_PROBE", "").split(",")
if "agent-wire" in _PROBES:
    import agent_wire_probe  # noqa: F401
if "gc-log" in _PROBES:
    import gc_probe  # noqa: F401
