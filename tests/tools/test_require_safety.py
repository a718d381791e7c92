"""``cmas run --require-safety``: a run whose safety filter's limit is breached is degraded (exit 2)
and says why; without the flag the same run is complete and its summary says NOT held."""

from __future__ import annotations

import json

import pytest
import yaml
from support import SCENARIOS, cmas_run, next_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.processes]


def test_a_breached_limit_degrades_a_run_that_required_safety(tmp_path):
    data = yaml.safe_load((SCENARIOS / "paper-limited.yaml").read_text())
    data["safety"].update(min_distance=1.5, sensing_range=3.0)  # follower_1 and follower_3 start 1.414 m apart
    scenario = tmp_path / "tight.yaml"
    scenario.write_text(yaml.safe_dump(data))
    common = ("--scenario", scenario, "--duration", 1, "--speed", 0, "--layout", "one-process")
    required = cmas_run(tmp_path / "required", *common, "--domain-id", next_domain_id(), "--require-safety")
    assert required.returncode == 2, required.stdout + required.stderr
    assert "run: status: degraded" in required.stdout
    assert "safety: closest pair 1.414 m, the filter's limit 1.5 m (--require-safety)" in required.stdout
    assert "filter limit 1.5 m NOT held, required" in required.stdout
    metrics = json.loads((tmp_path / "required" / "bag" / "metrics.json").read_text())
    assert metrics["health"]["safety_required"] and metrics["health"]["safety_shortfall"]
    reported = cmas_run(tmp_path / "reported", *common, "--domain-id", next_domain_id())
    assert reported.returncode == 0, reported.stdout + reported.stderr
    assert "run: status: complete" in reported.stdout and "filter limit 1.5 m NOT held" in reported.stdout
