"""The ``cmas`` command from a working directory outside the source tree, with AMENT_PREFIX_PATH
unset: the shipped scenario and gains are found through the ament index of the venv, and every
output goes under the working directory, none into the repository."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
import yaml
from support import REPO_ROOT, VENV

from cmas_common.resources import share_path

PYTHON = VENV / "bin" / "python"


def cmas(cwd: Path, *args, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m cmas_tools.cli ARGS`` in ``cwd``, without AMENT_PREFIX_PATH nor PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "PYTHONPATH")}
    return subprocess.run(
        [str(PYTHON), "-m", "cmas_tools.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def new_outputs_in_repository() -> set[str]:
    """Untracked or ignored paths under ``runs/`` and ``build/`` at the repository's root (the
    only places a misplaced output would land; other files are being edited by others)."""
    listing = subprocess.run(
        ["git", "status", "--porcelain", "--ignored", "--untracked-files=all", "--", "runs", "build"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {line[3:] for line in listing.splitlines() if line[:2] in ("??", "!!")}


def test_offline_finds_the_shipped_scenario_and_gains(tmp_path):
    result = cmas(tmp_path, "offline", "--scenario", "paper")
    assert result.returncode == 0, result.stdout + result.stderr
    figures = re.search(r"RMS x (\S+) m, y (\S+) m", result.stdout)
    assert figures and figures.groups() == ("0.0574", "0.1287"), result.stdout
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
@pytest.mark.processes
def test_run_writes_under_the_working_directory_only(tmp_path, domain_id):
    before = new_outputs_in_repository()
    args = ["--duration", 2, "--speed", 0, "--no-viz", "--layout", "one-process", "--domain-id", domain_id]
    result = cmas(tmp_path, "run", *args)
    assert result.returncode == 0, result.stdout + result.stderr
    (run,) = (tmp_path / "runs").iterdir()
    bag = run / "bag"
    assert (bag / "metadata.yaml").is_file() and (bag / "metrics.json").is_file()
    assert list(bag.glob("*.mcap")), "the bag holds no .mcap file"
    assert json.loads((bag / "metrics.json").read_text())["leader"]["rms_x"] > 0
    params = yaml.safe_load((bag / "run" / "params.yaml").read_text())
    gains = Path(params["/leader/controller"]["ros__parameters"]["gains_file"])
    assert gains == share_path("cmas_leader", "gains", "repaired.json").resolve()
    assert new_outputs_in_repository() - before == set()
