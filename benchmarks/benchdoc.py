"""What every benchmark script shares: the machine's description and docs/benchmarks.md sections."""

from __future__ import annotations

import os
import platform
import re
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "benchmarks.md"


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo), for the machine line of a benchmark."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def measured_on() -> str:
    """The opening of a benchmark section: when and on what machine (no final full stop)."""
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return f"Measured {stamp} on {os.cpu_count()} cores ({cpu_model()}), shared with other work"


def write_section(section: str, text: str, doc: Path = DOC) -> None:
    """Replace the ``section`` heading's part of ``doc`` with ``text`` (append it if absent)."""
    doc.parent.mkdir(parents=True, exist_ok=True)
    body = doc.read_text() if doc.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"^{re.escape(section)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(body):
        body = pattern.sub(lambda _: text, body)
    else:
        body = body.rstrip("\n") + "\n\n" + text
    doc.write_text(body.rstrip("\n") + "\n")
