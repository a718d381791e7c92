"""Delay margins of the consensus protocol (cmas_follower.delay_margin) against direct simulation.

The simulations are of the sampled linear delayed system with a delay buffer, as the code runs
it: the heading advances by h * omega (the unicycle integrates a held omega exactly) and the
speed by the exact hold update of FollowerConsensus. ``simulate`` is a numpy recursion; the first
test ties it, step for step, to FollowerConsensus.step itself.
"""

import math

import numpy as np
import pytest
import yaml
from support import SCENARIOS

from cmas_follower.consensus import FollowerConsensus
from cmas_follower.delay_margin import (
    common_delay_margin,
    consensus_matrix,
    delay_margins,
    edge_delay_certificate,
    eigenvalue_margin,
    ramp_lag,
    sampled_common_delay_margin,
    sampled_edge_delay_margin,
    sampled_spectral_radius,
)
from cmas_follower.graph import CommunicationGraph, GraphError


def paper_graph_and_period():
    """The graph and control period of scenarios/paper.yaml, read from the file."""
    scenario = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    config = {f["id"]: {"leader_weight": f.get("leader_weight", 0.0), "neighbours": f.get("neighbours", {})}
              for f in scenario["followers"]}  # fmt: skip
    return CommunicationGraph.from_config(config), 1.0 / scenario["rates"]["control"]


PAPER, H = paper_graph_and_period()
# A directed ring 1 -> 2 -> 3 -> 4 -> 1, the leader heard by 1 only: complex eigenvalues of L + M.
RING = CommunicationGraph.from_edges([1, 2, 3, 4], [(2, 1, 1.0), (3, 2, 1.0), (4, 3, 1.0), (1, 4, 1.0)], {1: 0.5})


def simulate(graph, h, steps, received, own, channel="heading", leader=lambda t: 0.0, seed=0):
    """Error x - x_0 of the sampled protocol, the neighbours' and leader's values ``received``
    steps old and the own heading ``own`` steps old; histories before t = 0 are the initial
    values. Returns (x, x0) over steps + 1 instants, each (steps + 1, N) and (steps + 1,)."""
    A = graph.L_plus_M
    n = len(A)
    k, W, m = np.diag(A), np.diag(np.diag(A)) - A, np.diag(graph.M)
    x = np.zeros((steps + 1, n))
    x[0] = np.random.default_rng(seed).uniform(-1, 1, n)
    x0 = np.array([leader(i * h) for i in range(steps + 1)])
    gain = -np.expm1(-k * h) / k
    for i in range(steps):
        heard = x[max(i - received, 0)]
        heard0 = x0[max(i - received, 0)]
        if channel == "heading":
            x[i + 1] = x[i] + h * (-k * x[max(i - own, 0)] + W @ heard + m * heard0)
        else:
            x[i + 1] = np.exp(-k * h) * x[i] + gain * (W @ heard + m * heard0)
    return x, x0


def peak(error, start, stop):
    return float(np.max(np.abs(error[start:stop])))


def decays(x, x0):
    """Whether the disagreement over the last tenth is below a hundredth of the first tenth's."""
    e = x - x0[:, None]
    tenth = len(e) // 10
    return peak(e, -tenth, None) < 0.01 * peak(e, 0, tenth)


def grows(x, x0):
    e = x - x0[:, None]
    tenth = len(e) // 10
    return peak(e, -tenth, None) > 2 * peak(e, 0, tenth)


def test_the_simulation_is_follower_consensus_step_for_step():
    """``simulate`` with delays against FollowerConsensus.step fed from the same delay buffer."""
    received, own, steps = 7, 3, 400
    ramp = lambda t: 0.1 * t + 0.3  # noqa: E731
    phi, phi0 = simulate(PAPER, H, steps, received, own, "heading", ramp, seed=1)
    v, v0 = simulate(PAPER, H, steps, received, 0, "speed", lambda t: 0.2, seed=2)
    ids = PAPER.followers
    laws = {f: FollowerConsensus.from_graph(PAPER, f, initial_speed=v[0, i]) for i, f in enumerate(ids)}
    heading = [phi[0].copy()]
    speed = [v[0].copy()]
    for step in range(steps):
        j, o = max(step - received, 0), max(step - own, 0)
        new_heading, new_speed = np.zeros(len(ids)), np.zeros(len(ids))
        for i, f in enumerate(ids):
            neighbours = {g: (heading[j][PAPER.index(g)], speed[j][PAPER.index(g)]) for g in PAPER.in_neighbours(f)}
            leader = (phi0[j], v0[j]) if PAPER.leader_weight(f) > 0 else None
            cmd = laws[f].step(heading[o][i], neighbours, leader, H)
            assert cmd.v == pytest.approx(speed[step][i], abs=1e-12)
            # the own heading in omega is `own` steps old, the robot's heading advances from its present one
            new_heading[i] = heading[step][i] + H * cmd.omega
            new_speed[i] = laws[f].speed
        heading.append(new_heading)
        speed.append(new_speed)
    np.testing.assert_allclose(np.array(heading), phi, atol=1e-10)
    np.testing.assert_allclose(np.array(speed), v, atol=1e-10)


# -- case (b): the own value delayed too -----------------------------------------------------


@pytest.mark.parametrize("graph", [PAPER, RING], ids=["paper", "ring"])
def test_sampled_margin_is_the_exact_stability_boundary(graph):
    """d* from the closed form: the augmented delayed system is stable at d*, unstable at d* + 1
    (and further on), and the simulation decays 10 % below d* and grows just above it."""
    d = sampled_common_delay_margin(graph, H)
    assert d > 10
    assert sampled_spectral_radius(graph, H, d, d) < 1 <= sampled_spectral_radius(graph, H, d + 1, d + 1)
    below = int(0.9 * d)
    assert decays(*simulate(graph, H, 10_000, below, below))
    assert grows(*simulate(graph, H, 15_000, d + 1, d + 1))


def test_the_ring_has_complex_eigenvalues_and_its_margin_uses_their_angle():
    lam = np.linalg.eigvals(RING.L_plus_M)
    assert np.max(np.abs(np.angle(lam))) > 0.7
    by_modulus = math.pi / 2 / np.max(np.abs(lam))  # the formula that ignores theta
    tau = common_delay_margin(RING)
    expected = min((math.pi / 2 - abs(np.angle(z))) / abs(z) for z in lam)
    assert tau == pytest.approx(expected, rel=1e-12)
    assert tau < 0.8 * by_modulus  # the angle matters here: the complex pair binds, not lambda_max
    assert eigenvalue_margin(lam[np.argmax(np.abs(lam))]) > 1.2 * tau


@pytest.mark.parametrize("graph", [PAPER, RING], ids=["paper", "ring"])
def test_continuous_margin_is_the_limit_of_fine_sampling(graph):
    """As h -> 0 the sampled margin tends to tau* less half a period (the hold)."""
    tau = common_delay_margin(graph)
    for h in (1e-2, 1e-3, 1e-4):
        d = sampled_common_delay_margin(graph, h)
        assert tau - 1.5 * h - 2 * h * h * tau <= d * h <= tau - 0.5 * h + 2 * h * h * tau


def test_continuous_margin_of_the_ring_against_a_finely_sampled_simulation():
    tau, h = common_delay_margin(RING), 1e-3
    below, above = round(0.9 * tau / h), round(1.1 * tau / h)
    assert decays(*simulate(RING, h, 80_000, below, below))
    assert grows(*simulate(RING, h, 80_000, above, above))


def test_symmetric_graph_recovers_the_first_order_formula():
    """Undirected path 1 - 2 - 3 with the leader heard by 1: tau* = pi / (2 lambda_max)."""
    graph = CommunicationGraph.from_edges([1, 2, 3], [(1, 2, 2.0), (2, 1, 2.0), (2, 3, 0.5), (3, 2, 0.5)], {1: 1.5})
    A = graph.L_plus_M
    np.testing.assert_array_equal(A, A.T)
    lam_max = np.max(np.linalg.eigvalsh(A))
    assert common_delay_margin(graph) == pytest.approx(math.pi / (2 * lam_max), rel=1e-12)
    assert sampled_common_delay_margin(graph, 1e-3) * 1e-3 == pytest.approx(math.pi / (2 * lam_max), abs=2e-3)


def test_eigenvalue_margin_against_polynomial_roots():
    """The closed form for one mode z^d (z - 1) + h lam against numpy's roots, over a grid of
    h|lam| and theta."""

    def radius(c, d):
        return np.max(np.abs(np.roots(np.r_[1.0, -1.0, np.zeros(d - 1), c]))) if d else abs(1 - c)

    checked = 0
    for modulus in (0.02, 0.1, 0.3, 0.7, 1.2, 1.9):
        for theta in (0.0, 0.3, 0.8, 1.2, 1.5):
            c = modulus * np.exp(1j * theta)
            d = int(eigenvalue_margin(c, 1.0))
            if d >= 0:
                assert radius(c, d) < 1, (modulus, theta, d)
                checked += 1
            for above in (d + 1, d + 2, 2 * d + 5):  # unstable from d + 1 on
                assert radius(c, above) >= 1, (modulus, theta, d, above)
    assert checked >= 20
    assert eigenvalue_margin(2.5, 1.0) == -1  # |1 - 2.5| > 1 and it stays unstable
    assert eigenvalue_margin(1.0) == pytest.approx(math.pi / 2)


# -- case (a): only the received values delayed (cmas's message delay) ------------------------


@pytest.mark.parametrize("graph", [PAPER, RING], ids=["paper", "ring"])
def test_received_delay_alone_is_stable_where_a_common_delay_is_not(graph):
    d = 2 * sampled_common_delay_margin(graph, H)  # a long delay: 3.1 s for the paper's graph
    if graph is RING:  # the exact radius (a dense eigenvalue problem of size N (d + 1): the ring's is small)
        assert sampled_spectral_radius(graph, H, d, d) > 1
        assert sampled_spectral_radius(graph, H, d, 0) < 1
        assert sampled_spectral_radius(graph, H, d, 0, "speed") < 1
    assert edge_delay_certificate(graph) < 1
    assert edge_delay_certificate(graph, H, "heading") < 1 and edge_delay_certificate(graph, H, "speed") < 1
    assert sampled_edge_delay_margin(graph, H) == math.inf
    assert sampled_edge_delay_margin(graph, H, "speed") == math.inf
    assert grows(*simulate(graph, H, 10_000, d, d))
    assert decays(*simulate(graph, H, 10_000, d, 0))
    assert decays(*simulate(graph, H, 10_000, d, 0, "speed", lambda t: 0.2))


def test_received_delay_in_a_graph_with_a_cycle_and_high_gains_is_scanned():
    """Heading gains h k_i > 1 void the comparison certificate; on a graph with a cycle the scan
    finds the first unstable delay, the simulation agrees, and stability can come back at a
    longer delay (so the margin is the first crossing, not a threshold)."""
    W = [[0.0, 0.0, 20.0], [32.0, 0.0, 11.0], [0.0, 90.0, 0.0]]
    graph = CommunicationGraph([1, 2, 3], W, [25.0, 0.0, 0.0])
    h = 0.02  # h k = 0.9, 0.86, 1.8
    assert edge_delay_certificate(graph, h, "heading") >= 1
    assert sampled_edge_delay_margin(graph, h) == 0
    assert sampled_spectral_radius(graph, h, 0, 0) < 1 <= sampled_spectral_radius(graph, h, 1, 0)
    assert sampled_spectral_radius(graph, h, 2, 0) < 1
    assert decays(*simulate(graph, h, 1_000, 0, 0))
    assert grows(*simulate(graph, h, 1_000, 1, 0))
    assert decays(*simulate(graph, h, 3_000, 2, 0))
    assert sampled_edge_delay_margin(graph, h, "speed") == math.inf  # the speed channel: never


def test_a_tree_with_high_gains_is_decided_by_each_follower_alone():
    """A tree: each follower's own factor |1 - h k_i| decides for every received delay, and the
    comparison certificate is exact (its matrix is triangular too)."""
    stable = CommunicationGraph.from_edges([1, 2], [(2, 1, 75.0)], {1: 60.0})  # h k = 1.2, 1.5
    assert edge_delay_certificate(stable, H) == pytest.approx(0.5)
    assert sampled_edge_delay_margin(stable, H) == math.inf
    assert sampled_spectral_radius(stable, H, 150, 0) < 1
    assert decays(*simulate(stable, H, 2_000, 150, 0))
    unstable = CommunicationGraph.from_edges([1, 2], [(2, 1, 110.0)], {1: 60.0})  # h k = 2.2
    assert sampled_edge_delay_margin(unstable, H) == -1
    assert sampled_spectral_radius(unstable, H, 0, 0) > 1


@pytest.mark.parametrize("graph", [PAPER, RING], ids=["paper", "ring"])
def test_received_delay_adds_lag_behind_a_ramping_leader(graph):
    """Case (a): phi_0 - phi_i -> omega_r l_i with l = (L + M)^-1 (1 + tau K 1), exactly in the
    sampled recursion; case (b): the undelayed lag."""
    omega_r, d = 0.1, 20
    steps = 15_000 if graph is RING else 3_000  # the ring's slow mode: 1 / 0.105 s
    for own, expected in ((0, ramp_lag(graph, d * H)), (d, ramp_lag(graph, d * H, d * H))):
        x, x0 = simulate(graph, H, steps, d, own, "heading", lambda t: omega_r * t)
        np.testing.assert_allclose(x0[-1] - x[-1], omega_r * expected, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ramp_lag(graph, d * H, d * H), np.linalg.solve(graph.L_plus_M, np.ones(len(x[0]))))


def test_paper_graph_figures():
    """The numbers docs/robustness.md quotes, from the paper scenario's graph at its rate."""
    m = delay_margins(PAPER, H)
    assert H == 0.02
    np.testing.assert_allclose(m.eigenvalues, np.ones(5))
    assert m.common_margin == pytest.approx(math.pi / 2)
    assert m.sampled_common_steps == 78 and m.sampled_common_margin == pytest.approx(1.56)
    assert m.edge_certificate_heading == pytest.approx(0.98)
    np.testing.assert_allclose(m.lag, [1, 1, 2, 2, 2])
    np.testing.assert_allclose(m.lag_per_delay, [1, 1, 2, 2, 2])
    assert len(m.lines(PAPER.followers)) == 4


# -- bad input --------------------------------------------------------------------------------


def test_bad_graphs_are_clear_errors():
    with pytest.raises(GraphError, match="weights must be finite and >= 0"):
        CommunicationGraph([1, 2], [[0, -1.0], [1.0, 0]], [1.0, 0])
    with pytest.raises(
        GraphError, match=r"off-diagonal entries must be <= 0 \(weights a_ij >= 0\), positive at \[\(1, 0\)\]"
    ):
        common_delay_margin([[1.0, 0.0], [0.5, 0.5]])
    with pytest.raises(GraphError, match=r"leader weights m_i and must be >= 0, negative in rows \[1\]"):
        consensus_matrix([[1.0, 0.0], [-2.0, 1.0]])
    with pytest.raises(GraphError, match=r"no path from the leader to follower\(s\) \[0\]"):
        sampled_common_delay_margin([[0.0, 0.0], [0.0, 1.0]], H)  # follower 0 hears nobody
    cut = CommunicationGraph.from_edges([1, 2, 3], [(2, 3, 1.0), (3, 2, 1.0)], {1: 1.0}, require_leader_path=False)
    for margin in (common_delay_margin, lambda g: delay_margins(g, H), lambda g: sampled_spectral_radius(g, H, 3)):
        with pytest.raises(GraphError, match=r"no path from the leader to follower\(s\) \[2, 3\]"):
            margin(cut)
    with pytest.raises(GraphError, match=r"expected a square \(N, N\) matrix, got shape \(2, 3\)"):
        consensus_matrix(np.ones((2, 3)))
    with pytest.raises(GraphError, match="entries must be finite"):
        consensus_matrix([[1.0, math.nan], [0.0, 1.0]])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: sampled_common_delay_margin(PAPER, 0.0), "period: expected a positive number, got 0"),
        (lambda: sampled_common_delay_margin(PAPER, math.nan), "period: expected a positive number"),
        (lambda: sampled_spectral_radius(PAPER, True, 3), "period: expected a positive number, got True"),
        (lambda: sampled_spectral_radius(PAPER, H, -1), "received_steps: expected a whole number >= 0, got -1"),
        (lambda: sampled_spectral_radius(PAPER, H, 2.5), "received_steps: expected a whole number >= 0"),
        (lambda: sampled_spectral_radius(PAPER, H, 3, 1, "speed"), "own_steps: the speed channel has no delayed"),
        (lambda: sampled_spectral_radius(PAPER, H, 3, 0, "yaw"), "channel: expected one of heading, speed"),
        (lambda: ramp_lag(PAPER, -0.1), "received_delay: expected a number >= 0, got -0.1"),
        (lambda: eigenvalue_margin(-1.0), "lam: expected an eigenvalue with a positive real part"),
    ],
)
def test_bad_arguments_are_clear_errors(call, message):
    with pytest.raises(GraphError, match=message.replace("(", r"\(").replace(")", r"\)")):
        call()
