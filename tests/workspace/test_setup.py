"""The setup script refuses a broken machine with one clear line and a non-zero exit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from support import REPO_ROOT

SETUP = REPO_ROOT / "scripts" / "setup"


def run_setup(env_overrides: dict[str, str]) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_overrides}
    return subprocess.run(["bash", str(SETUP)], env=env, capture_output=True, text=True, timeout=60)


def test_wrong_python_version_is_named(tmp_path):
    fake = tmp_path / "python3.9"
    fake.write_text("#!/bin/sh\nif [ \"$1\" = --version ]; then echo 'Python 3.9.2'; exit 0; fi\nexit 1\n")
    fake.chmod(0o755)
    result = run_setup({"CMAS_PYTHON": str(fake)})
    assert result.returncode != 0
    errors = [line for line in result.stderr.splitlines() if line.startswith("setup: error:")]
    assert len(errors) == 1, result.stderr
    assert "Python 3.11 is required" in errors[0] and "3.9.2" in errors[0]


def test_missing_cmake_is_named(tmp_path):
    """PATH holds every usual tool but cmake: setup stops before touching anything."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for folder in ("/usr/local/bin", "/usr/bin", "/bin"):
        for tool in Path(folder).iterdir():
            if tool.name != "cmake" and not (bin_dir / tool.name).exists():
                (bin_dir / tool.name).symlink_to(tool)
    python = Path(sys.base_prefix) / "bin" / "python3.11"  # the interpreter the venv was made from
    result = run_setup({"PATH": str(bin_dir), "CMAS_PYTHON": str(python)})
    assert result.returncode != 0
    assert "setup: error: cmake is missing" in result.stderr, result.stderr
