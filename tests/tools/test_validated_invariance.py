"""The invariance proof of the bounded design's level sets for the real loop, and what breaks it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import REPO_ROOT

from cmas_common.actuators import ActuatorLimits
from cmas_common.resources import share_path
from cmas_leader.convex_law import ConvexController
from cmas_leader.gainfile import GainSet, load_gainfile
from cmas_leader.trajectories import Circle
from cmas_leader.validated.certificate import CertificateCheck, check_matrices, level_sets, load_certificate, loop_of
from cmas_leader.validated.coverage import recheck_level
from cmas_leader.validated.invariance import check_cover, find_cover, level_set, position_bound, quadratic
from cmas_leader.validated.sampled_loop import sampled_loop, sine_error_step
from cmas_tools.analysis.offline import simulate_tracking

BURGER = ActuatorLimits(0.22, 2.84)
PAPER_CIRCLE = Circle(center=(0.0, 0.0), radius=2.0, speed=0.2, direction=1, start_phase=0.0)


@pytest.fixture(scope="module")
def design():
    gf = load_gainfile(share_path("cmas_leader", "gains/bounded.json"))
    return gf.gain_set(), gf.certificate["Q"]


def _boundary(Q, level, n, seed=0):
    """n points s on {V = level} with |e_s| < 1."""
    ls = level_set(Q, level, 0.0)
    z = np.random.default_rng(seed).normal(size=(n, 3))
    z *= math.sqrt(level) / np.linalg.norm(z, axis=1)[:, None]
    s = (ls.M @ z.T).T
    return s[np.abs(s[:, 2]) < 1], ls


def _one_period_by_simulation(gains, s):
    """The error after one 50 Hz period from error s at t = 0, by the offline simulator (RK4)."""
    ref = PAPER_CIRCLE.sample(0.0)
    out = []
    for e_x, e_y, e_s in s:
        phi = ref.phi - math.asin(e_s)
        pose = (
            ref.x - math.cos(phi) * e_x + math.sin(phi) * e_y,
            ref.y - math.sin(phi) * e_x - math.cos(phi) * e_y,
            phi,
        )
        run = simulate_tracking(ConvexController(gains), PAPER_CIRCLE, pose, 0.02, limits=BURGER)
        out.append(run.error[-1])
    return np.array(out)


def test_the_shipped_ellipsoid_is_invariant_with_a_certified_decay(design):
    gains, Q = design
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    ls = level_set(Q, 1.0, 0.007)
    found = find_cover(loop, ls)
    assert found.holds, found.reason
    again = check_cover(loop, ls, found.flags)
    assert again.holds and again.leaves == found.leaves
    # independent of the intervals: the float map on random points of the set decreases V as claimed
    s, _ = _boundary(Q, 1.0, 20000)
    s *= np.random.default_rng(1).uniform(0, 1, (len(s), 1)) ** (1 / 3)
    nxt = sine_error_step(loop, s[:, 0], s[:, 1], s[:, 2])
    assert np.all(quadratic(ls.P, nxt[:3]) <= (1 - 0.007) * quadratic(ls.P, tuple(s.T)))
    kappa = position_bound(ls)
    assert kappa is not None and np.all(s[:, 0] ** 2 + s[:, 1] ** 2 <= kappa * quadratic(ls.P, tuple(s.T)))


def test_a_tampered_cover_does_not_verify(design):
    gains, Q = design
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    ls = level_set(Q, 1.0, 0.007)
    flags = find_cover(loop, ls).flags
    hex_part, count = flags.split(":")
    first_split = 0  # the root is split: clearing its bit leaves the cube as one leaf, which fails
    tampered = f"{int(hex_part[:2], 16) & ~(0x80 >> first_split):02x}{hex_part[2:]}:{count}"
    assert not check_cover(loop, ls, tampered).holds
    assert not check_cover(loop, ls, hex_part + ":" + str(int(count) + 8)).holds
    assert not check_cover(loop, level_set(Q, 1.0, 0.009), flags).holds  # a faster decay than proved


def test_an_ellipsoid_enlarged_until_a_simulation_leaves_it_fails(design):
    gains, Q = design
    level = 6.0
    s, ls = _boundary(Q, level, 20000)
    loop = sampled_loop(gains, 0.2, 0.1, 50.0, BURGER)
    nxt = sine_error_step(loop, s[:, 0], s[:, 1], s[:, 2])
    leaving = s[(quadratic(ls.P, nxt[:3]) > level) | (nxt[3] <= 0)]
    assert len(leaving) > 0
    simulated = _one_period_by_simulation(gains, leaving[:3])
    assert np.any((quadratic(ls.P, tuple(simulated[:, :3].T)) > level) | (simulated[:, 3] <= 0))
    assert not find_cover(loop, level_set(Q, level, 0.0), max_depth=6).holds


def test_a_gain_scaled_to_break_it_fails(design):
    gains, Q = design
    weak = GainSet(gains.formulation, gains.names, gains.bounds, gains.F * 0.1, False)
    s, ls = _boundary(Q, 1.0, 20000)
    loop = sampled_loop(weak, 0.2, 0.1, 50.0, BURGER)
    nxt = sine_error_step(loop, s[:, 0], s[:, 1], s[:, 2])
    growing = s[quadratic(ls.P, nxt[:3]) > quadratic(ls.P, tuple(s.T))]
    assert len(growing) > 0
    simulated = _one_period_by_simulation(weak, growing[:3])
    assert np.any(quadratic(ls.P, tuple(simulated[:, :3].T)) > 1.0)
    assert not find_cover(loop, level_set(Q, 1.0, 0.0), max_depth=6).holds


def test_the_shipped_run_certificate_is_about_the_shipped_gains_and_its_covers_recheck():
    """gains/bounded.certificate.json (cmas certify) must be made again when bounded.json changes."""
    gains = REPO_ROOT / "ros2_ws/src/cmas_leader/gains/bounded.json"
    gf = load_gainfile(gains)
    data = load_certificate(gains.with_name("bounded.certificate.json"))
    assert data["gains_sha256"] == gf.data["sha256"], "bounded.json changed: run cmas certify again"
    check = CertificateCheck()
    check_matrices(data, gf, check)
    assert check.passed, check.render()
    loop = loop_of(data, gf)
    for ls, stored in zip(level_sets(data), data["levels"]):
        holds, reason, leaves = recheck_level(loop, ls, stored["cover"])
        assert holds and leaves == stored["leaves"], reason
    assert {run["name"] for run in data["runs"] if run["covered"]} == {"scenario", "heading-off", "behind"}
