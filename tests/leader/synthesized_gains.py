"""Gain files for the leader's tests, synthesized with the library once per test session.

What ``cmas synth --config FILE --out GAINS`` does (``cmas_tools.commands.synth``), without the
command: load the config, synthesize, write the certified outcome with ``gainfile_data`` and
``write_gainfile``. Every module that needs a freshly synthesized file of a formulation shares the
one written first, whichever module asks first.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from support import SYNTHESIS_CONFIGS

from cmas_leader.gainfile import gainfile_data, write_gainfile
from cmas_leader.synthesis import Certified, load_config, synthesize

_written: dict[str, Path] = {}


def synthesized_gainfile(name: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The gain file synthesized from the shipped config ``<name>.yaml`` (synthesized on the first
    call of the session). It is shared: read it, or copy it to edit it."""
    if name not in _written:
        config_path = SYNTHESIS_CONFIGS / f"{name}.yaml"
        outcome = synthesize(load_config(config_path))
        assert isinstance(outcome, Certified), outcome.render()
        path = tmp_path_factory.mktemp(f"synthesized-{name}") / f"{name}.json"
        write_gainfile(path, gainfile_data(outcome, f"tests/leader: synthesized from {config_path}"))
        _written[name] = path
    return _written[name]
