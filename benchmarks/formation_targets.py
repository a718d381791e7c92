"""Measurement (not a test): the issue 22 targets with the formation team offline.

Five followers (Fig. 4's graph, a circle of places 0.6 m round the leader) with Burger limits on
the 2 m circle at 0.15 m/s (every place within 0.9 v_max: check_formation), two laps: from 0.3 m
off their places; the same with 0.2 s delay and 30 % loss; starting crossed (each at the mirror
image of its place), with the places assigned by proximity at the start (``crossed``) and kept
as given, the deadlock breaker alone (``crossed_fixed``). A team of 25 (24 followers in a ring of 2.3 m, 0.6 m apart, on a 4 m circle
at 0.1 m/s; followers 1-3 hear the leader, follower i hears follower i - 3), fresh and with 0.2 s
delay and 30 % loss. One line of figures per case.

    .venv/bin/python benchmarks/formation_targets.py [--cases five late crossed crossed_fixed team team_late]
        [--duration S]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from cmas_follower.formation import check_formation, circle, place_reference
from cmas_follower.graph import CommunicationGraph
from cmas_tools.analysis.formation_offline import BURGER, FormationSetup, circle_start, simulate_formation


def five(**kwargs) -> FormationSetup:
    graph, places = CommunicationGraph.paper_fig4(), circle(5, 0.6)
    check_formation(dict(zip(graph.followers, places, strict=True)), 0.15, 0.075, BURGER)
    return FormationSetup(places, graph, circle_start(places, seed=1), duration=2 * 2 * math.pi * 2 / 0.15, **kwargs)


def crossed(**kwargs) -> FormationSetup:
    setup = five(**kwargs)
    start = setup.initial_poses.copy()
    leader = (*start[0], 0.15, 0.075)
    for i, offset in enumerate(setup.offsets):
        x, y, _, _, _ = place_reference(leader, -offset)
        start[i + 1] = (x, y, start[0, 2])
    return FormationSetup(setup.offsets, setup.graph, start, duration=setup.duration, **kwargs)


def crossed_assigned(**kwargs) -> FormationSetup:
    return crossed(assign_places=True, **kwargs)


def team(duration: float = 120.0, **kwargs) -> FormationSetup:
    n = 24
    followers = [f"follower_{i}" for i in range(1, n + 1)]
    edges = [(followers[i], followers[i - 3], 1.0) for i in range(3, n)]
    graph = CommunicationGraph.from_edges(followers, edges, {f: 1.0 for f in followers[:3]})
    places = circle(n, 0.6)
    check_formation(dict(zip(followers, places, strict=True)), 0.1, 0.025, BURGER)
    start = circle_start(places, radius=4.0, speed=0.1, displacement=0.1, seed=2)
    return FormationSetup(places, graph, start, duration=duration, radius=4.0, speed=0.1, **kwargs)


CASES = {
    "five": lambda d: five(),
    "late": lambda d: five(delay=0.2, loss=0.3, seed=4),
    "crossed": lambda d: crossed_assigned(),
    "crossed_fixed": lambda d: crossed(),
    "team": lambda d: team(d),
    "team_late": lambda d: team(d, delay=0.2, loss=0.3, seed=5),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--duration", type=float, default=120.0, help="s, for the 25-robot cases")
    args = parser.parse_args()
    for name in args.cases:
        setup = CASES[name](args.duration)
        start = time.process_time()
        run = simulate_formation(setup)
        cpu = time.process_time() - start
        s = run.summary()
        print(
            f"{name}: {len(setup.offsets)} followers, {setup.duration:.1f} s (lap {s['lap_s']:.1f} s), "
            f"delay {setup.delay} s, loss {setup.loss:.0%}, CPU {cpu:.1f} s\n"
            f"  within 5 cm of its place from (s): max {max(s['within_5cm_from_s']):.2f}\n"
            f"  RMS over the second half (m): max {max(s['rms_second_half_m']):.2e}\n"
            f"  |heading error| over the last quarter (rad): max {max(s['steady_heading_error_rad']):.2e}\n"
            f"  estimate position error at the end (m): max {np.nanmax(s['estimate_position_error_end_m']):.2e}\n"
            f"  filter: changed {max(s['filter_changed_fraction']):.1%} of steps at most, largest change "
            f"{max(s['filter_largest_change']):.3f}, infeasible steps {sum(s['filter_infeasible_steps'])}, "
            f"circulating steps {sum(s['circulating_steps'])}\n"
            f"  min distance {s['min_distance_m']:.3f} m at {s['min_distance_time_s']:.2f} s (agents "
            f"{s['min_distance_pair']}), collisions {s['collisions']}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
