"""A sweep over a formation scenario runs the formation team offline (the observer, the formation
law and the safety filter, the modules the nodes run): safety against the sensor's loss, from the
sweep's spec to its table."""

from __future__ import annotations

import math

from support import SCENARIOS

from cmas_tools.commands.sweep import evaluate_chunk
from cmas_tools.sweep import load_sweep


def test_a_sweep_of_the_formation_scenario_maps_safety_against_loss(tmp_path):
    spec_file = tmp_path / "loss.yaml"
    spec_file.write_text(
        f"scenario: {SCENARIOS / 'formation.yaml'}\n"
        "duration: 12\n"
        "design: grid\n"
        "parameters:\n"
        "  safety.sensing_loss: [0.0, 0.3]\n"
        "  safety.sensing_delay: [0.0, 0.2]\n"
    )
    spec = load_sweep(spec_file)
    results = dict(evaluate_chunk(spec, spec.points))
    assert len(results) == 4
    for figures in results.values():
        assert "error" not in figures, figures
        assert figures["formation.collisions"] == 0 and figures["formation.min_distance_m"] >= 0.3
        assert math.isfinite(figures["formation.time_to_place_s"]) and figures["formation.time_to_place_s"] < 12
    fresh = next(results[p.index] for p in spec.points if not any(p.values.values()))
    late = next(results[p.index] for p in spec.points if all(p.values.values()))
    assert late["formation.filter_active"] > fresh["formation.filter_active"]  # stale news: larger margins
