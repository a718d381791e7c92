"""Benchmark probe (not part of cmas): on ``PYTHONPATH`` with ``CMAS_PROBE=agent-wire``, every
Python process of a run loads :mod:`agent_wire_probe`, which puts the agents on the wire path
(``benchmarks/bench_scale.py --ab-probe agent-wire``). Without ``CMAS_PROBE`` it does nothing."""

import os

if "agent-wire" in os.environ.get("CMAS_PROBE", "").split(","):
    import agent_wire_probe  # noqa: F401
