"""The distributed observer of the leader (cmas_follower.leader_observer)."""

import math

import numpy as np
import pytest

from cmas_follower.consensus import team_rates
from cmas_follower.graph import CommunicationGraph
from cmas_follower.leader_observer import LeaderEstimate, LeaderObserver, iteration_matrix, propagate
from cmas_sim.kinematics import rk4_step

T = 0.02
FIG4 = CommunicationGraph.paper_fig4()


def leader_at(t: float, v=0.2, omega=0.1) -> LeaderEstimate:
    """A leader on the paper's circle (2 m, 0.2 m/s), from (2, 0) heading north at t = 0."""
    return LeaderEstimate(2.0, 0.0, math.pi / 2, v, omega, 0.0).at(t)


def run_team(graph, observers, seconds, leader=leader_at, start=None):
    """Every observer updated each period from its neighbours' estimates of the previous period
    and the leader's state; the estimates at the end, by follower."""
    shared = dict(start or {})
    for k in range(int(round(seconds / T))):
        t = k * T
        estimates = {}
        for f, obs in observers.items():
            heard = {j: shared[j] for j in obs.neighbour_weights if j in shared}
            estimates[f] = obs.update(t, heard, leader(t) if obs.leader_weight > 0 else None)
        shared = {f: e for f, e in estimates.items() if e is not None}
    return shared


def test_propagate_is_the_exact_arc():
    for v, omega in ((0.2, 0.1), (0.2, 0.0), (-0.1, 2.8), (0.0, 1.0)):
        exact = propagate(1.0, -2.0, 0.3, v, omega, 1.7)
        fine = rk4_step(np.array([1.0, -2.0, 0.3]), v, omega, 1.7 / 2000, steps=2000)
        np.testing.assert_allclose(exact, fine, atol=1e-10)


def test_a_follower_three_hops_from_the_leader_learns_its_whole_state():
    chain = CommunicationGraph.from_edges([1, 2, 3], [(2, 1, 1.0), (3, 2, 1.0)], {1: 1.0})
    observers = {f: LeaderObserver.from_graph(chain, f) for f in chain.followers}
    # follower 1 starts with a wrong estimate: v and omega off, a metre away
    observers[1].estimate = LeaderEstimate(1.0, 1.0, 0.0, 0.05, -0.3, 0.0)
    estimates = run_team(chain, observers, 30.0)
    truth = leader_at(30.0 - T)
    for f in (1, 2, 3):
        np.testing.assert_allclose(estimates[f].as_array(), truth.as_array(), atol=1e-6)


def test_the_observer_removes_the_paper_protocols_heading_lag():
    """The paper protocol's headings lag the leader's by omega_r (L + M)^-1 1 (0.1, 0.1, 0.2,
    0.2, 0.2 rad on Fig. 4); the observer's heading estimates have no lag."""
    omega_r = 0.1
    lag = omega_r * np.linalg.solve(FIG4.L_plus_M, np.ones(5))
    np.testing.assert_allclose(lag, [0.1, 0.1, 0.2, 0.2, 0.2])
    phi = np.full(5, math.pi / 2)
    dt = 0.01  # Euler on eq. (30): its steady lag under a ramp is omega_r (L + M)^-1 1 at any step
    for k in range(int(100 / dt)):  # the paper protocol, eq. (30)
        phi = phi + dt * team_rates(FIG4.L, FIG4.M, phi, math.pi / 2 + omega_r * k * dt)
    paper_lag = math.pi / 2 + omega_r * 100 - phi
    np.testing.assert_allclose(paper_lag, lag, atol=1e-3)
    observers = {f: LeaderObserver.from_graph(FIG4, f) for f in FIG4.followers}
    for obs in observers.values():
        obs.estimate = LeaderEstimate(0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0)  # knows nothing of the motion
    estimates = run_team(FIG4, observers, 100.0)
    truth = leader_at(100.0 - T)
    observer_lag = [math.remainder(truth.heading - estimates[f].heading, 2 * math.pi) for f in FIG4.followers]
    assert max(abs(e) for e in observer_lag) < 1e-9 < min(paper_lag)


def test_the_iteration_contracts_iff_the_leader_reaches_everyone():
    rho = max(abs(np.linalg.eigvals(iteration_matrix(FIG4.L, FIG4.M, 5.0, T))))
    assert rho < 1
    cut = CommunicationGraph.from_edges([1, 2, 3], [(3, 2, 1.0), (2, 3, 1.0)], {1: 1.0}, require_leader_path=False)
    assert max(abs(np.linalg.eigvals(iteration_matrix(cut.L, cut.M, 5.0, T)))) == pytest.approx(1.0)


def test_estimates_are_propagated_from_their_stamps():
    """A follower that hears only a 0.3 s old leader state still estimates the present exactly."""
    obs = LeaderObserver({}, leader_weight=1.0, timeout=0.5)
    for k in range(200):
        t = k * T
        late = leader_at(max(0.0, t - 0.3))
        obs.update(t, {}, late)
    np.testing.assert_allclose(obs.estimate.as_array(), leader_at(199 * T).as_array(), atol=1e-9)


def test_a_stale_source_is_not_used_and_one_exactly_timeout_old_is():
    obs = LeaderObserver({"f1": 1.0}, timeout=0.5)
    obs.estimate = LeaderEstimate(0.0, 0.0, 0.0, 0.2, 0.0, 1.0)
    wrong = LeaderEstimate(5.0, 5.0, 1.0, 0.0, 0.0, 1.0)
    held = obs.update(1.5 + 1e-9, {"f1": wrong})  # 0.5 s + 1e-9 old: stale, the estimate only propagates
    assert (held.x, held.y, held.v) == pytest.approx((0.2 * (0.5 + 1e-9), 0.0, 0.2))
    obs.estimate = LeaderEstimate(0.0, 0.0, 0.0, 0.2, 0.0, 1.0)
    used = obs.update(1.5, {"f1": wrong})  # exactly 0.5 s old: used
    assert used.x > 0.2 * 0.5 + 0.1 and used.v < 0.2


def test_no_estimate_until_a_first_source_and_then_that_source():
    obs = LeaderObserver({"f1": 1.0})
    assert obs.update(0.0, {}) is None
    first = obs.update(0.1, {"f1": leader_at(0.0)})
    np.testing.assert_allclose(first.as_array(), leader_at(0.1).as_array(), atol=1e-12)


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="gain: expected a positive number"):
        LeaderObserver({}, 1.0, gain=0.0)
    with pytest.raises(ValueError, match="timeout: expected a positive number"):
        LeaderObserver({}, 1.0, timeout=-1.0)
    with pytest.raises(ValueError, match="needs at least one neighbour or a leader weight"):
        LeaderObserver({}, 0.0)
    with pytest.raises(ValueError, match=r"neighbour_weights.f1: expected a positive number"):
        LeaderObserver({"f1": 0.0}, 1.0)
