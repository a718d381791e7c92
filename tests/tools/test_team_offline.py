"""The team offline (cmas_tools.analysis.team_offline): a batch of runs equals each run alone bit
for bit, the leader equals simulate_tracking and a lockstep ``cmas run``'s bit for bit, the
followers are within the spread DDS delivery order causes; the vectorised helpers (consensus,
leader laws, wire arithmetic) equal the scalar ones; bad inputs are clear errors;
``cmas offline --team``."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from support import GAINS, SCENARIOS, cmas_run, next_domain_id
from team_reference import simulate_team_reference

from cmas_common.angles import HeadingUnwrapper
from cmas_common.delay_line import DelayLine
from cmas_common.fates import draw_stream, fates
from cmas_common.impairments import (
    ActuatorDisturbance,
    ChannelSpec,
    Delay,
    Loss,
    NetworkSpec,
)
from cmas_common.wire import heading_through_quaternion
from cmas_follower.consensus import FollowerConsensus, TeamConsensus, follower_decision
from cmas_follower.delay_margin import sampled_spectral_radius
from cmas_leader.controllers import make_controller
from cmas_leader.kanayama import KanayamaController
from cmas_leader.tracking import ReferenceSample
from cmas_tools.analysis.team_offline import (
    NO_NETWORK,
    RunSpec,
    TeamRun,
    figures_from_metrics,
    simulate_team,
    simulate_team_batch,
    team_figures,
    team_model,
)
from cmas_tools.analysis.team_offline.odometry import delayed_steps, headings_through_quaternion, remainder
from cmas_tools.commands.offline import main as offline_main
from cmas_tools.commands.offline import offline_leader_run
from cmas_tools.scenario import ScenarioError, load_scenario, scenario_from_dict

PAPER = load_scenario(SCENARIOS / "paper.yaml")
ARRAYS = ("pose", "command", "consensus", "status", "error", "feedback", "command_raw", "zeta_clipped")


def assert_same_run(batch, r, alone):
    """Run r of ``batch`` and the single run ``alone``: every array equal, bit for bit."""
    np.testing.assert_array_equal(batch.t, alone.t)
    np.testing.assert_array_equal(batch.reference, alone.reference)
    for name in ARRAYS:
        mine, its = getattr(batch, name)[r], getattr(alone, name)[0]
        assert np.array_equal(mine, its), f"run {r}: {name} differs by up to {np.max(np.abs(mine - its)):.3g}"


# -- a batch is its runs --------------------------------------------------------------------------
def test_a_batch_of_runs_equals_each_run_alone_bit_for_bit():
    """Different noise seeds and levels and timeouts in one batch: each run equals the scalar
    reference of that run alone (one robot, one message, one scalar call at a time)."""
    model = team_model(PAPER, duration=6.0)  # over 256 steps: the noise is drawn in blocks
    runs = [
        RunSpec(),
        RunSpec(noise_seed=7, position_std=0.01, heading_std=0.02),
        RunSpec(noise_seed=8, position_std=0.01, heading_std=0.0),
        RunSpec(neighbour_timeout=0.01),  # below one control period: every follower stands still
    ]
    batch = simulate_team(model, runs)
    assert batch.pose.shape == (4, 6, 301, 3) and batch.command.shape == (4, 6, 301, 2)
    for r, spec in enumerate(runs):
        assert_same_run(batch, r, simulate_team_reference(model, spec))
    assert not np.array_equal(batch.pose[1], batch.pose[2]), "the seeds and levels make different runs"
    assert (batch.status[3, 1:, 1:] == 2).all() and (batch.command[3, 1:] == 0).all(), "stale: they stand still"
    assert (batch.status[0, 1:, 1:] == 0).all() and (batch.status[0, 1:, 0] == 1).all(), "waiting at step 0 only"


def test_the_scalar_reference_is_the_nodes_arithmetic_on_a_hand_checked_step():
    """Step 1 of follower_3 (hears follower_1, a_31 = 1): omega = heading_1(step 0) - heading_3(step 1)
    and v = its initial speed, as follower_decision gives them from what it heard at step 0."""
    run = simulate_team_reference(team_model(PAPER, duration=0.1))
    f1, f3 = 1, 3
    omega = run.consensus[0, f1, 0, 0] - run.pose[0, f3, 1, 2]
    assert run.command[0, f3, 1, 1] == 0.0 + 1.0 * omega
    assert run.command[0, f3, 1, 0] == PAPER.followers[2].initial_speed
    assert run.consensus[0, f1, 0, 1] == 0.0, "follower_1 waited at step 0: it published speed 0"


def test_the_leader_is_simulate_trackings_bit_for_bit():
    for controller in ("convex", "kanayama"):
        model = team_model(PAPER, duration=10.0, controller=controller)
        batch = simulate_team(model, 2)
        alone = offline_leader_run(PAPER, 10.0, controller)
        for r in range(2):
            lead = batch.leader_run(r)
            for name in ("t", "pose", "reference", "reference_velocity", "command", "command_raw", "error"):
                assert np.array_equal(getattr(lead, name), getattr(alone, name)), f"{controller}: {name}"
            assert np.array_equal(lead.zeta_clipped, alone.zeta_clipped)


def test_the_leader_is_simulate_trackings_under_actuator_limits():
    limited = load_scenario(SCENARIOS / "paper-limited.yaml")
    batch = simulate_team(team_model(limited, duration=5.0), 1)
    alone = offline_leader_run(limited, 5.0)
    assert np.array_equal(batch.leader_run().pose, alone.pose)
    assert np.abs(batch.command[0, :, :, 0]).max() <= limited.v_max, "every robot is saturated"


# -- the vectorised helpers are the scalar ones -------------------------------------------------
def test_the_wire_arithmetic_is_the_scalar_one_bit_for_bit():
    rng = np.random.default_rng(1)
    yaw = np.concatenate([rng.uniform(-50, 50, 20000), [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, 1e-300]])
    expected = np.array([heading_through_quaternion(float(v)) for v in yaw])
    assert np.array_equal(headings_through_quaternion(yaw), expected)
    assert np.array_equal(headings_through_quaternion(yaw.reshape(2, -1)), expected.reshape(2, -1))
    two_pi = 2.0 * math.pi
    ties = np.array([0.5, 1.5, 2.5, -0.5, -1.5, -2.5]) * two_pi  # exact multiples of pi: the even quotient
    x = np.concatenate([rng.uniform(-40, 40, 20000), rng.normal(0, 1e-3, 1000), ties, [0.0, -0.0, 1e6]])
    assert np.array_equal(remainder(x, two_pi), np.array([math.remainder(v, two_pi) for v in x]))
    # and so an unwrapped heading
    wrapped = np.array([heading_through_quaternion(v) for v in np.cumsum(rng.normal(0, 0.3, 500))])
    scalar = HeadingUnwrapper()
    values = [scalar(w) for w in wrapped]
    mine = [wrapped[0]]
    for w in wrapped[1:]:
        mine.append(mine[-1] + remainder(np.array([w - mine[-1]]), two_pi)[0])
    assert np.array_equal(mine, values)


def test_the_batch_leader_laws_are_the_scalar_ones_bit_for_bit():
    law, _ = make_controller("convex", str(GAINS / "repaired.json"))
    rng = np.random.default_rng(2)
    for _ in range(30):
        rows = int(rng.integers(1, 200))
        poses = rng.normal(size=(rows, 3)) * [3, 3, 6]
        ref = ReferenceSample(*rng.normal(size=3), float(rng.uniform(0, 0.3)), float(rng.normal()))
        for controller in (law, KanayamaController(kx=2.0, ky=30.0, ktheta=9.0)):
            batch = controller.command_batch(poses, ref)
            for r in range(rows):
                one = controller.command(poses[r], ref)
                assert (one.v, one.omega, one.zeta_clipped) == (batch.v[r], batch.omega[r], batch.zeta_clipped[r])
                assert np.array_equal(one.error, batch.error[r]) and np.array_equal(one.u_b, batch.u_b[r])
                assert np.array_equal(one.zeta, batch.zeta[r])
    before = law.clipped_evaluations
    law.command_batch(np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]), ReferenceSample(0.0, 0.0, 0.0, 0.2, 0.1))
    assert law.clipped_evaluations == before + 1, "the far robot's zeta is clipped and counted"


def random_team(rng, n_followers):
    """A random graph's FollowerConsensus objects (ids f0.., the leader 'L'), some without neighbours."""
    followers = {}
    for i in range(n_followers):
        others = [f"f{j}" for j in range(n_followers) if j != i]
        picked = rng.choice(others, size=int(rng.integers(0, min(3, len(others)) + 1)), replace=False)
        weights = {str(j): float(rng.uniform(0.1, 3)) for j in picked}
        leader = float(rng.uniform(0.1, 2)) if (not weights or rng.random() < 0.5) else 0.0
        followers[f"f{i}"] = FollowerConsensus(weights, leader, float(rng.normal()))
    return followers


@pytest.mark.parametrize("integration", ["exact", "euler"])
def test_team_consensus_is_follower_decision_bit_for_bit(integration):
    """Random graphs, states heard or not, stale or not, non-finite: every follower of every run
    gets follower_decision's (v, omega, status) and speed state."""
    rng = np.random.default_rng(3)
    dt, timeout = 0.02, 0.5
    for _ in range(40):
        n = int(rng.integers(1, 7))
        template = random_team(rng, n)
        for c in template.values():
            c.integration = integration
        team = TeamConsensus(template, "L", dt)
        runs, t = 5, 10.0
        shape = (runs, n, team.slots)
        heard = rng.random(shape) < 0.9
        stamp = t - rng.choice([0.0, 0.02, 0.4, 0.6], size=shape)
        head, spd = rng.normal(size=shape) * 3, rng.normal(size=shape)
        head[rng.random(shape) < 0.03] = np.nan
        heading, speed = rng.normal(size=(runs, n)) * 3, rng.normal(size=(runs, n))
        decision = team.decide(
            t, heading, speed, heard, stamp, np.where(heard, head, 0), np.where(heard, spd, 0), timeout
        )
        for r in range(runs):
            for i, fid in enumerate(team.ids):
                one = FollowerConsensus(
                    template[fid].neighbour_weights, template[fid].leader_weight, float(speed[r, i]), integration
                )
                held = {
                    source: (stamp[r, i, s], head[r, i, s], spd[r, i, s])
                    for s, source in enumerate(team.slot_sources[i])
                    if source is not None and heard[r, i, s]
                }
                v, omega, status = follower_decision(one, held, "L", t, float(heading[r, i]), timeout, dt)
                assert (v, omega) == (decision.v[r, i], decision.omega[r, i]), (fid, status)
                assert status.split(" ")[0] == (
                    "bad" if decision.status[r, i] == 3 else ("ok", "waiting", "stale")[decision.status[r, i]]
                )
                assert one.speed == decision.speed[r, i]


# -- the ROS path ---------------------------------------------------------------------------------
#: The spread DDS delivery order causes in the follower figures of a 5 s lockstep run of the paper
#: scenario: max abs difference, offline minus ROS, over the five followers and five runs of
#: ``cmas run --scenario paper --speed 0 --duration 5`` (2 cores, Debian 12, 2026-12-15; a
#: settling time not reached counts as the run's 5 s). The test allows three times it
#: (``MARGIN``: five runs need not show the worst delivery order), and settling times at least
#: ``TIME_FLOOR`` (they move in whole control steps of 0.02 s).
SPREAD_5S = {
    "final_speed_error": 0.0123,
    "final_heading_error": 0.0106,
    "heading_lag": 0.0118,
    "peak_abs_speed_error": 0.0,
    "peak_v": 0.136,
    "peak_omega": 0.0391,
    "control_energy": 0.176,
    "final_distance": 0.0409,
    "speed_settling_time": 0.32,
    "heading_settling_time": 0.02,
    "unhealthy_steps": 1,
}
MARGIN = 3.0
TIME_FLOOR = 0.1


def tolerance(key: str) -> float:
    allowed = MARGIN * SPREAD_5S[key]
    return max(allowed, TIME_FLOOR) if key.endswith("settling_time") else allowed


@pytest.fixture(scope="module")
def ros_run(paper_lockstep_run):
    """The session's 5 s lockstep run of the paper scenario (tests/conftest.py), its bag."""
    out, result = paper_lockstep_run
    assert result.returncode == 0, result.stdout + result.stderr
    return out / "bag"


@pytest.mark.ros
@pytest.mark.processes
def test_the_team_offline_matches_a_lockstep_run(ros_run):
    """The leader bit for bit (its series and every leader figure); the followers' figures within
    the measured spread (with its margin)."""
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    batch = simulate_team(team_model(PAPER, duration=5.0), 1)
    team = read_team(open_bag(ros_run))
    leader = team.agents[team.leader]
    assert np.array_equal(leader.t, batch.t) and len(batch.t) == 251
    assert np.array_equal(leader.pose, batch.pose[0, 0]), "the leader's pose, bit for bit"
    assert np.array_equal(leader.command, batch.command[0, 0]), "the leader's commands, bit for bit"
    assert np.array_equal(leader.consensus, batch.consensus[0, 0]), "what the followers hear from it"
    assert np.array_equal(team.tracking.error, batch.error[0])
    ros = figures_from_metrics(json.loads((ros_run / "metrics.json").read_text()))
    mine = json.loads(json.dumps(team_figures(batch)))  # as metrics.json holds them
    assert mine["leader"] == ros["leader"], "every leader figure, exactly"
    for fid, f in mine["followers"].items():
        for key in SPREAD_5S:
            ours, theirs = (5.0 if v is None else v for v in (f[key], ros["followers"][fid][key]))
            assert abs(ours - theirs) <= tolerance(key) + 1e-12, f"{fid}.{key}: offline {ours}, ROS {theirs}"
        offsets = np.subtract(f["final_offset"], ros["followers"][fid]["final_offset"])
        assert np.abs(offsets).max() <= MARGIN * 0.0791, f"{fid}.final_offset (measured spread 0.0791 m)"
        assert f["initial_offset"] == ros["followers"][fid]["initial_offset"] and f["samples"] == 251


def test_the_simulation_imports_without_rclpy():
    code = "import sys, cmas_tools.analysis.team_offline; print('rclpy' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.strip() == "False", result.stdout + result.stderr


# -- impairments ----------------------------------------------------------------------------------
def channel(delay=None, loss=None, duplicate=0.0) -> ChannelSpec:
    return ChannelSpec(delay or Delay(), loss or Loss(), duplicate)


NETWORKS = [
    NetworkSpec(seed=1, default=channel(Delay("fixed", value=0.1))),
    NetworkSpec(seed=2, default=channel(Delay("uniform", low=0.0, high=0.2), duplicate=0.3)),  # reordering
    NetworkSpec(seed=3, default=channel(loss=Loss("bernoulli", p=0.3))),
    NetworkSpec(
        seed=4,
        default=channel(
            Delay("uniform", low=0.01, high=0.05),
            Loss("gilbert_elliott", p_good_to_bad=0.1, p_bad_to_good=0.3, loss_in_good=0.01, loss_in_bad=0.8),
            0.1,
        ),
        overrides={("leader", "follower_1"): channel(Delay("fixed", value=0.3))},
    ),
    NO_NETWORK,
]


def test_impaired_runs_of_a_batch_equal_each_run_through_the_nodes_inbound_layer():
    """Each run alone goes through cmas_common.impairments.Inbox per follower, as FollowerNode
    does (offer on arrival, apply what is due at each decision); the batch works the same fates
    out beforehand from the vectorised functions: the same runs bit for bit, the same counts."""
    model = team_model(PAPER, duration=4.0)
    runs = [RunSpec(network=net) for net in NETWORKS]
    batch = simulate_team(model, runs)
    for r, spec in enumerate(runs):
        alone = simulate_team_reference(model, spec)
        assert_same_run(batch, r, alone)
        assert batch.network is not None and batch.network[r] == (alone.network[0] if alone.network else [])
    lossy = batch.network[2]
    assert [(e["source"], e["target"]) for e in lossy] == model.edges
    dropped = sum(e["dropped"] for e in lossy) / sum(e["offered"] for e in lossy)
    assert 0.25 <= dropped <= 0.35, f"30 % Bernoulli loss dropped {dropped:.1%}"
    assert any(e["duplicated"] for e in batch.network[1]) and batch.network[4] == []
    assert not np.array_equal(batch.consensus[0, 1:], batch.consensus[4, 1:]), "the network changes the followers"
    assert np.array_equal(batch.pose[0, 0], batch.pose[4, 0]), "and never the leader"


def test_a_delay_on_every_edge_adds_its_lag_to_the_followers_heading():
    """A fixed delay d on every edge: a state is applied at the first decision at or after its
    release, so a hop lags by max(1, ceil(d / T)) control periods instead of one, and the steady
    heading lag of a follower h hops from the leader grows to h omega_r (1/m + that delay); the
    settling is later."""
    model = team_model(PAPER, duration=30.0)
    delays = [0.0, 0.1, 0.25, 0.5]
    runs = [
        RunSpec(network=NetworkSpec(default=channel(Delay("fixed", value=d))), neighbour_timeout=1.0) for d in delays
    ]
    figures = [team_figures(run) for run in simulate_team_batch_of(model, runs)]
    T, omega_r = 0.02, PAPER.trajectory().sample(10.0).omega
    for fid, hops in [("follower_1", 1), ("follower_3", 2), ("follower_5", 2)]:
        lags = [f["followers"][fid]["heading_lag"] for f in figures]
        settling = [f["followers"][fid]["heading_settling_time"] for f in figures]
        assert lags == sorted(lags, reverse=True) and len(set(lags)) == len(lags), f"{fid}: the lag grows: {lags}"
        assert settling == sorted(settling), f"{fid}: settles later: {settling}"
        for d, lag in zip(delays, lags):
            steps = max(1, math.ceil(d / T - 1e-6))
            assert lag == pytest.approx(-hops * omega_r * (1.0 + steps * T), abs=2e-4), (fid, d)


def simulate_team_batch_of(model, runs):
    batch = simulate_team(model, runs)
    return [TeamRun(batch, r) for r in range(len(runs))]


def test_a_scenarios_network_section_is_the_batchs_and_no_network_overrides_it():
    lossy = load_scenario(SCENARIOS / "paper-lossy.yaml")
    assert lossy.network is not None
    model = team_model(lossy, duration=2.0)
    (run,) = simulate_team_batch([lossy], [2.0])
    assert_same_run(run.batch, run.index, simulate_team_reference(model))
    assert run.batch.network is not None and sum(e["dropped"] for e in run.batch.network[0]) > 0
    clean = simulate_team(model, [RunSpec(network=NO_NETWORK)])
    assert_same_run(clean, 0, simulate_team(team_model(PAPER, duration=2.0), 1))


def silenced_lossy_data() -> dict:
    """paper-lossy (uniform delays, 5 % Bernoulli loss by default, 30 % on leader -> follower_1)
    with denser Gilbert–Elliott bursts on follower_2 -> follower_5, and silence faults on both
    lossy edges and on a default one."""
    data = paper_data("paper-lossy")
    data["name"] = "silenced-lossy"
    data["leader"]["gains"] = str(GAINS / "repaired.json")
    data["leader"].pop("synthesis")
    bursts = {"p_good_to_bad": 0.2, "p_bad_to_good": 0.3, "loss_in_good": 0.05, "loss_in_bad": 0.9}
    data["network"]["edges"][1]["loss"] = {"model": "gilbert_elliott", **bursts}
    data["faults"] = [
        {"silence": {"from": "leader", "to": "follower_1"}, "start": 1.0, "end": 2.0},
        {"silence": {"from": "follower_2", "to": "follower_5"}, "start": 0.5, "end": 1.5},
        {"silence": {"from": "follower_1", "to": "follower_3"}, "start": 2.5, "end": 2.9},
    ]
    return data


def test_a_silence_over_a_lossy_edge_is_the_inbound_layers_and_counts_each_state_once():
    """The batch drops a silenced state after its draws, as the nodes' Inbox does (the reference
    runs it): the same runs bit for bit and the same counts; on every edge offered = delivered +
    dropped + silenced, the silenced states those of the windows, the dropped ones the stream's
    losses outside them (a silenced state is never counted as dropped, lost or not)."""
    scenario = scenario_from_dict(silenced_lossy_data(), SCENARIOS / "paper.yaml")
    assert scenario.network is not None
    model = team_model(scenario, duration=4.0)
    batch = simulate_team(model, 1)
    alone = simulate_team_reference(model)
    assert_same_run(batch, 0, alone)
    assert batch.network is not None and alone.network is not None
    assert batch.network[0] == alone.network[0], "the counts are the inbound layer's"
    n = len(batch.t)
    silences = {(f.source, f.target): (f.start, f.end) for f in scenario.faults}
    for edge in batch.network[0]:
        key = (edge["source"], edge["target"])
        start, end = silences.get(key, (0.0, 0.0))
        quiet = (batch.t >= start - 1e-9) & (batch.t < end - 1e-9)
        stream = fates(scenario.network.channel(*key), draw_stream(scenario.network.seed, *key, n))
        assert edge["offered"] == n, key
        assert edge["silenced"] == int(quiet.sum()) == round((end - start) * 50), edge
        assert edge["dropped"] == int((~stream.delivered & ~quiet).sum()), edge
        assert edge["delivered"] + edge["dropped"] + edge["silenced"] == edge["offered"], edge
        if key in silences:  # the case under test: the stream loses states inside the window and outside
            assert (~stream.delivered & quiet).any() and edge["dropped"] > 0, edge


def test_a_network_whose_delay_outlasts_the_timeout_is_refused():
    slow = NetworkSpec(default=channel(Delay("fixed", value=0.5)))
    with pytest.raises(ValueError, match=r"runs\[1\]\.neighbour_timeout: expected more than 0\.52 s"):
        simulate_team(team_model(PAPER, duration=0.1), [RunSpec(), RunSpec(network=slow)])
    with pytest.raises(ValueError, match=r"runs\[0\]\.network: expected a NetworkSpec"):
        simulate_team(team_model(PAPER, duration=0.1), [RunSpec(network="lossy")])


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_with_delays_longer_than_a_control_period_the_ros_run_is_the_team_offline_bit_for_bit(tmp_path):
    """Every state delayed 0.03-0.07 s (and 20 % lost): a state is due two or more decisions after
    it is sent, long after DDS delivered it, so delivery order no longer matters: every robot's
    series, every figure and every edge's counts are the offline's exactly. In one process (the
    same nodes and topics, tests/tools/test_layouts.py): about 10 s here, 15 s as processes."""
    import yaml

    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data["leader"]["gains"] = str(GAINS / "repaired.json")
    data["network"] = {
        "seed": 5,
        "default": {"delay": {"model": "uniform", "low": 0.03, "high": 0.07}, "loss": {"model": "bernoulli", "p": 0.2}},
    }
    path = tmp_path / "delayed.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    result = cmas_run(out, "--scenario", path, "--duration", 5, "--speed", 0, "--domain-id", next_domain_id())
    assert result.returncode == 0, result.stdout + result.stderr
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    batch = simulate_team(team_model(load_scenario(path), 5.0), 1)
    team = read_team(open_bag(out / "bag"))
    for i, robot in enumerate(batch.robots):
        agent = team.agents[robot]
        for name in ("pose", "command", "consensus"):
            assert np.array_equal(getattr(agent, name), getattr(batch, name)[0, i]), f"{robot}: {name}"
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert json.loads(json.dumps(team_figures(batch))) == figures_from_metrics(metrics)
    ros_edges = metrics["network"]["edges"]
    for edge in batch.network[0]:
        theirs = ros_edges[f"{edge['source']}->{edge['target']}"]
        assert {k: theirs[k] for k in edge} == edge, f"{edge['source']} -> {edge['target']}"


# -- a robot's own impairments: odometry delay, actuator disturbance -----------------------------
def paper_data(name: str = "paper") -> dict:
    import yaml

    return yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())


def impaired_data(base: str = "paper") -> dict:
    """The paper scenario (``base``: or paper-limited) with every robot's own impairments: odometry
    delays of 0 to 0.1 s (0.03 and 0.05 not whole control periods), disturbances of every key,
    defaults and entries."""
    data = paper_data(base)
    data["name"] = "robot-impaired"
    data["leader"]["gains"] = str(GAINS / ("bounded.json" if base == "paper-limited" else "repaired.json"))
    data["leader"].pop("synthesis")
    data["robot_defaults"] = {"odom_delay": 0.03, "disturbance": {"slip": 0.05, "omega_bias": 0.02}}
    data["leader"].update(odom_delay=0.05, disturbance={"v_bias": 0.01, "slip": 0.1, "omega_slip": 0.05})
    data["followers"][2]["odom_delay"] = 0.0
    data["followers"][4].update(odom_delay=0.1, disturbance={"v_bias": -0.01})
    return data


IMPAIRED = scenario_from_dict(impaired_data(), SCENARIOS / "paper.yaml")
IMPAIRED_LIMITED = scenario_from_dict(impaired_data("paper-limited"), SCENARIOS / "paper.yaml")


def test_the_delay_lines_index_arithmetic_is_delayline_bit_for_bit():
    """The batch's step of the pose each agent decides on is what DelayLine.push returns, for
    delays on, between and just off the control period's multiples, and longer than the run."""
    t = team_model(PAPER, duration=3.0).times()
    for delay in [0.0, 1e-10, 0.01, 0.019999999, 0.02, 0.03, 0.04, 0.05, 0.0300000001, 0.3, 0.7, 10.0]:
        line = DelayLine(delay)
        expected = [line.push(tk, k) for k, tk in enumerate(t.tolist())]
        assert np.array_equal(delayed_steps(t, delay), expected), delay
    assert np.array_equal(delayed_steps(t, 0.05)[10:], np.arange(7, len(t) - 3)), "0.05 s: 3 steps late"


def test_a_robots_own_impairments_in_a_batch_equal_each_run_alone_bit_for_bit():
    """The scenario's odometry delays and disturbances (run 0), and runs that change them (a
    delay for every robot or per robot, 0 among them; disturbances), with noise and a network:
    each run equals the scalar reference, which runs every agent's DelayLine and the simulator's
    disturb_command."""
    model = team_model(IMPAIRED, duration=4.0)
    runs = [
        RunSpec(),
        RunSpec(odom_delay=0.0, disturbance=ActuatorDisturbance()),  # the clean paper team
        RunSpec(odom_delay=0.07),
        RunSpec(odom_delay={"leader": 0.0, "follower_2": 0.24}, disturbance={"follower_1": {"omega_slip": -0.2}}),
        RunSpec(noise_seed=3, position_std=0.01, heading_std=0.01, disturbance=ActuatorDisturbance(v_bias=0.02)),
        RunSpec(odom_delay=0.3, neighbour_timeout=1.0, network=NETWORKS[1]),
    ]
    batch = simulate_team(model, runs)
    for r, spec in enumerate(runs):
        assert_same_run(batch, r, simulate_team_reference(model, spec))
    assert_same_run(batch, 1, simulate_team(team_model(PAPER, duration=4.0), 1))
    for r in (0, 2, 3, 4, 5):
        assert not np.array_equal(batch.pose[r, 1:], batch.pose[1, 1:]), f"run {r}: the impairments change the team"


def test_a_disturbed_robot_does_the_disturbed_command_and_a_delayed_one_sees_its_pose_late():
    """Followers that stand still (their neighbours' states are always stale) but are pushed by a
    speed bias drift at that speed along their heading; with an odometry delay d each sees the
    pose of ceil(d / T) steps before, the first one until then."""
    model = team_model(PAPER, duration=2.0)
    pushed = {f.id: ActuatorDisturbance(v_bias=0.05 * (i + 1)) for i, f in enumerate(PAPER.followers)}
    runs = [
        RunSpec(neighbour_timeout=0.01, disturbance=pushed),
        RunSpec(neighbour_timeout=0.01, disturbance=pushed, odom_delay={"follower_1": 0.05, "follower_4": 0.2}),
    ]
    batch = simulate_team(model, runs)
    assert (batch.command[:, 1:] == 0).all(), "they command nothing"
    for i, f in enumerate(PAPER.followers, start=1):
        drift = batch.pose[0, i, -1, :2] - batch.pose[0, i, 0, :2]
        assert np.allclose(drift, [0.0, 0.05 * i * 2.0], atol=1e-12), f"{f.id} drifted {drift}"
    assert np.array_equal(batch.pose[0, 0], simulate_team(model, 1).pose[0, 0]), "the leader is not pushed"
    for i, lag in [(1, 3), (4, 10), (2, 0)]:
        delayed, now = batch.pose[1, i], batch.pose[0, i]
        assert np.array_equal(delayed[lag:], now[: len(now) - lag]), f"robot {i}: {lag} steps late"
        assert (delayed[:lag] == now[0]).all(), f"robot {i}: its first pose until then"


def test_scenarios_that_differ_in_a_robots_impairments_share_a_batch(tmp_path):
    """A sweep over robot_defaults.odom_delay and a disturbance: one batch, each run its scenario's."""
    scenarios = []
    for delay, slip in [(0.0, 0.0), (0.05, 0.0), (0.3, 0.1)]:
        data = impaired_data()
        data["robot_defaults"] = {"odom_delay": delay, "disturbance": {"slip": slip}}
        scenarios.append(scenario_from_dict(data, SCENARIOS / "paper.yaml"))
    runs = simulate_team_batch(scenarios, [1.0] * 3)
    assert runs[0].batch is runs[1].batch is runs[2].batch
    for run, scenario in zip(runs, scenarios):
        assert_same_run(run.batch, run.index, simulate_team_reference(team_model(scenario, 1.0)))


#: The paper's graph with every weight x10 (tests/tools/test_robot_impairments.py's, the ROS path's
#: version of the next test): the sampled margin of an odometry delay is 7 control steps.
HEAVY_WEIGHT = 10.0


def test_an_odometry_delay_past_the_sampled_margin_grows_the_followers_turn_rates():
    """cmas_follower.delay_margin: with an odometry delay of d steps the own heading is d steps old
    and a neighbour's d + 1; the spectral radius is < 1 at d = 5 and > 1 at d = 15. On the team
    offline the followers' commanded turn rates (max |omega| over the last 2 s against 0.5-1 s)
    die out at 5 steps and grow at 15 (measured: x0.012 and x13; the ROS path: x0.006 and x12)."""
    data = paper_data()
    for f in data["followers"]:
        f["leader_weight"] = f.get("leader_weight", 0.0) * HEAVY_WEIGHT
        f["neighbours"] = {j: w * HEAVY_WEIGHT for j, w in f.get("neighbours", {}).items()}
    heavy = scenario_from_dict(data, SCENARIOS / "paper.yaml")
    steps = (5, 15)
    runs = [RunSpec(odom_delay={f.id: d * 0.02 for f in heavy.followers}) for d in steps]
    batch = simulate_team(team_model(heavy, duration=6.0), runs)
    assert (batch.status[:, 1:, 1:] == 0).all(), "no follower stops: what grows is the consensus"
    for r, d in enumerate(steps):
        radius = sampled_spectral_radius(heavy.graph(), 0.02, received_steps=d + 1, own_steps=d)
        assert (radius < 1) == (d == 5), f"the theory: spectral radius {radius:.4f} at {d} steps"
        omega = np.abs(batch.command[r, 1:, :, 1])
        growth = omega[:, -100:].max() / omega[:, 25:50].max()
        if d == 5:
            assert growth < 0.1, f"below the margin the turn rates die out: x{growth:.3g}"
        else:
            assert growth > 3, f"past the margin they grow: x{growth:.3g}"


@pytest.fixture(scope="module")
def impaired_ros_run(tmp_path_factory):
    """A 3 s lockstep run of :data:`IMPAIRED_LIMITED` (about 14 s of wall time here)."""
    import yaml

    folder = tmp_path_factory.mktemp("robot_impaired")
    path = folder / "robot-impaired.yaml"
    path.write_text(yaml.safe_dump(impaired_data("paper-limited")))
    result = cmas_run(
        folder / "run", "--scenario", path, "--duration", 3, "--speed", 0, "--domain-id", next_domain_id()
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return folder / "run" / "bag"


@pytest.mark.ros
@pytest.mark.processes
def test_with_a_robots_own_impairments_the_team_offline_matches_a_lockstep_run(impaired_ros_run):
    """Odometry delays (the leader's 0.05 s, 2.5 control periods) and actuator disturbances on
    every robot, a TurtleBot3's limits: the leader bit for bit (series, tracking error, every
    figure), the followers' figures within the measured DDS-order spread of the clean 5 s runs
    (with its margin). Measured over 6 runs (2026-12-15), this scenario's spread is within
    SPREAD_5S itself (final speed error 0.0091 m/s, heading lag 0.0104 rad, peak_omega 0.035
    rad/s, final distance 0.0053 m). Without limits (:data:`IMPAIRED`) it is not: the leader's
    delayed high-gain start swings its speed from -9 to +5 m/s in 0.3 s, and which of its states
    a follower used moves the follower's final distance by up to 0.2 m (11 runs)."""
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    batch = simulate_team(team_model(IMPAIRED_LIMITED, duration=3.0), 1)
    team = read_team(open_bag(impaired_ros_run))
    leader = team.agents[team.leader]
    assert np.array_equal(leader.t, batch.t) and len(batch.t) == 151
    for name in ("pose", "command", "consensus"):
        assert np.array_equal(getattr(leader, name), getattr(batch, name)[0, 0]), f"the leader's {name}, bit for bit"
    assert np.array_equal(team.tracking.error, batch.error[0])
    ros = figures_from_metrics(json.loads((impaired_ros_run / "metrics.json").read_text()))
    mine = json.loads(json.dumps(team_figures(batch)))
    assert mine["leader"] == ros["leader"], "every leader figure, exactly"
    for fid, f in mine["followers"].items():
        for key in SPREAD_5S:
            ours, theirs = (3.0 if v is None else v for v in (f[key], ros["followers"][fid][key]))
            assert abs(ours - theirs) <= tolerance(key) + 1e-12, f"{fid}.{key}: offline {ours}, ROS {theirs}"
        offsets = np.subtract(f["final_offset"], ros["followers"][fid]["final_offset"])
        assert np.abs(offsets).max() <= MARGIN * 0.0791, f"{fid}.final_offset (measured spread 0.0791 m)"


# -- a switching graph (graph_schedule:) ----------------------------------------------------------
SWITCHING = load_scenario(SCENARIOS / "paper-switching.yaml")


def switch_at_4_data() -> dict:
    """The paper scenario whose follower_3 switches from follower_1 to follower_2 at 4 s (each
    graph connected alone; follower_3's node subscribes to both, the edge follower_2 -> follower_3
    is new). follower_2 hears the leader with m_2 = 2: with the paper's m_2 = 1 followers 1 and 2
    publish the same consensus states bit for bit, and the switch would change no number."""
    data = paper_data()
    data["name"] = "switch-at-4"
    data["leader"]["gains"] = str(GAINS / "repaired.json")
    data["leader"].pop("synthesis")
    data["followers"][1]["leader_weight"] = 2.0
    after = {f["id"]: {k: f[k] for k in ("leader_weight", "neighbours") if k in f} for f in data["followers"]}
    after["follower_3"] = {"neighbours": {"follower_2": 1.0}}
    data["graph_schedule"] = {"graphs": [{"at": 4.0, "followers": after}]}
    return data


SWITCH_AT_4 = scenario_from_dict(switch_at_4_data(), SCENARIOS / "paper.yaml")


def test_a_switching_graph_in_a_batch_equals_each_run_alone_bit_for_bit():
    """paper-switching (jointly connected, followers cut off) over its first switches (4 s: A,
    8 s: B) and the 4 s switch of follower_3, with noise and per-edge networks (checked against the
    union of the schedule's edges): each run equals the scalar reference, which reweights each
    follower's FollowerConsensus as its node does; the switches listed are the nodes'."""
    for scenario, duration in ((SWITCHING, 10.0), (SWITCH_AT_4, 6.0)):
        model = team_model(scenario, duration=duration)
        runs = [
            RunSpec(),
            RunSpec(noise_seed=5, position_std=0.01, heading_std=0.01),
            RunSpec(network=NETWORKS[1], neighbour_timeout=1.0),
            RunSpec(network=NETWORKS[3]),
        ]
        batch = simulate_team(model, runs)
        for r, spec in enumerate(runs):
            alone = simulate_team_reference(model, spec)
            assert_same_run(batch, r, alone)
            assert alone.graph_switches == batch.graph_switches
            assert batch.network is not None and batch.network[r] == (alone.network[0] if alone.network else [])
        assert [(e["source"], e["target"]) for e in batch.network[2]] == model.edges
    assert ("follower_2", "follower_3") in model.edges and ("follower_1", "follower_3") in model.edges
    assert batch.graph_switches["follower_3"] == [{"graph": 1, "at": 4.0, "applied": 4.0, "changed": True}]
    assert batch.graph_switches["follower_1"] == [{"graph": 1, "at": 4.0, "applied": 4.0, "changed": False}]


def test_a_switch_changes_the_team_from_its_time_on_and_a_cut_off_follower_holds():
    """Until 4 s the switching team is its fixed graph's bit for bit, then follower_3 differs; in graph A
    (4-8 s of paper-switching) follower_2 and follower_4 hear nobody: healthy, turning at 0, their
    speed state kept; in graph B follower_1 and follower_3 are."""
    switching = simulate_team(team_model(SWITCH_AT_4, duration=6.0), 1)
    data = switch_at_4_data()
    data.pop("graph_schedule")
    fixed = simulate_team(team_model(scenario_from_dict(data, SCENARIOS / "paper.yaml"), duration=6.0), 1)
    k = int(np.flatnonzero(switching.t >= 4.0)[0])
    assert np.array_equal(switching.command[0, :, :k], fixed.command[0, :, :k]), "the same team until the switch"
    assert not np.array_equal(switching.command[0, 3, k:], fixed.command[0, 3, k:]), "follower_3 hears follower_2"
    others = [0, 1, 2, 4, 5]  # nobody hears follower_3
    assert np.array_equal(switching.command[0, others], fixed.command[0, others]), "and no one else changes"
    run = simulate_team(team_model(SWITCHING, duration=10.0), 1)
    t = run.t
    for cut_off, (start, end) in [((2, 4), (4.0, 8.0)), ((1, 3), (8.0, 10.0))]:
        during = (t >= start - 1e-9) & (t < end - 1e-9)
        first = int(np.flatnonzero(during)[0])
        for i in cut_off:
            assert (run.status[0, i, during] == 0).all(), f"robot {i} stays healthy"
            assert (run.command[0, i, during, 1] == 0.0).all(), f"robot {i} turns at 0"
            assert (run.consensus[0, i, during, 1] == run.consensus[0, i, first, 1]).all(), f"robot {i} keeps v_i"
            assert run.consensus[0, i, first, 1] != 0.0, "at the speed it had agreed"
    assert (run.status[0, 1:, 1:] == 0).all(), "no follower ever stops"


def test_team_consensus_of_a_cut_off_follower_is_follower_decision_bit_for_bit():
    """TeamConsensus after a reweight to no source (a switching graph), one follower or all cut
    off: v_i held, omega = 0, ok; beside it a follower with sources, unchanged."""
    dt, t, timeout = 0.02, 3.0, 0.5
    for weights in ([({}, 0.0), ({"a": 1.5}, 0.5)], [({}, 0.0), ({}, 0.0)]):
        template = {}
        for i, (w, m) in enumerate(weights):
            c = FollowerConsensus({"x": 1.0}, 1.0, 0.3 * (i + 1), allow_isolated=True)
            c.reweight(w, m)
            template[f"f{i}"] = c
        team = TeamConsensus(template, "L", dt)
        shape = (2, 2, team.slots)
        heard = np.ones(shape, dtype=bool)
        stamp, head, spd = np.full(shape, t - dt), np.full(shape, 0.7), np.full(shape, 0.1)
        heading, speed = np.array([[0.2, -0.4], [1.0, 2.0]]), np.array([[0.3, 0.6], [-0.5, 0.25]])
        decision = team.decide(t, heading, speed, heard, stamp, head, spd, timeout)
        for r in range(2):
            for i, fid in enumerate(team.ids):
                one = FollowerConsensus({}, 0.0, float(speed[r, i]), allow_isolated=True)
                one.reweight(template[fid].neighbour_weights, template[fid].leader_weight)
                held = {s: (t - dt, 0.7, 0.1) for s in ("a", "L")}
                v, omega, status = follower_decision(one, held, "L", t, float(heading[r, i]), timeout, dt)
                assert status == "ok" and decision.status[r, i] == 0
                assert (v, omega, one.speed) == (decision.v[r, i], decision.omega[r, i], decision.speed[r, i])
        assert decision.omega[:, 0].tolist() == [0.0, 0.0] and decision.speed[:, 0].tolist() == speed[:, 0].tolist()


def test_scenarios_that_differ_in_their_graph_schedule_do_not_share_a_batch():
    runs = simulate_team_batch([PAPER, SWITCH_AT_4, PAPER], [1.0] * 3)
    assert runs[0].batch is runs[2].batch and runs[1].batch is not runs[0].batch
    assert runs[1].batch.graph_switches is not None and runs[0].batch.graph_switches is None
    assert_same_run(runs[1].batch, runs[1].index, simulate_team_reference(team_model(SWITCH_AT_4, 1.0)))


#: The spread DDS delivery order causes in the follower figures of the 4 s switch: max abs
#: difference, offline minus ROS, over the five followers and 4 lockstep runs of
#: ``cmas run --scenario <SWITCH_AT_4> --speed 0 --duration 6`` (2 cores, Debian 12, 2026-12-15).
#: Within the clean runs' SPREAD_5S but for peak_omega (0.110 rad/s: follower_2's m_2 = 2 doubles
#: the turn rate a different leader state makes); the test allows MARGIN times the larger of the two.
SPREAD_SWITCH = {
    "final_speed_error": 0.0022,
    "final_heading_error": 0.0039,
    "heading_lag": 0.0045,
    "peak_abs_speed_error": 0.0,
    "peak_v": 0.0661,
    "peak_omega": 0.1098,
    "control_energy": 0.111,
    "final_distance": 0.0425,
    "speed_settling_time": 0.18,
    "heading_settling_time": 0.04,
    "unhealthy_steps": 1,
}


@pytest.fixture(scope="module")
def switching_ros_run(tmp_path_factory):
    """A 6 s lockstep run of :data:`SWITCH_AT_4` (about 12 s of wall time here)."""
    import yaml

    folder = tmp_path_factory.mktemp("switching")
    path = folder / "switch-at-4.yaml"
    path.write_text(yaml.safe_dump(switch_at_4_data()))
    result = cmas_run(
        folder / "run", "--scenario", path, "--duration", 6, "--speed", 0, "--domain-id", next_domain_id()
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return folder / "run"


@pytest.mark.ros
@pytest.mark.processes
def test_with_a_switching_graph_the_team_offline_matches_a_lockstep_run(switching_ros_run):
    """The leader bit for bit (series, tracking error, every figure), every follower's
    ``graph_switches`` as its node lists them, the followers' figures within the DDS-order spread."""
    from cmas_tools.analysis.run_metrics import read_team
    from cmas_tools.bag.reader import open_bag

    bag = switching_ros_run / "bag"
    batch = simulate_team(team_model(SWITCH_AT_4, duration=6.0), 1)
    team = read_team(open_bag(bag))
    leader = team.agents[team.leader]
    assert np.array_equal(leader.t, batch.t) and len(batch.t) == 301
    for name in ("pose", "command", "consensus"):
        assert np.array_equal(getattr(leader, name), getattr(batch, name)[0, 0]), f"the leader's {name}, bit for bit"
    assert np.array_equal(team.tracking.error, batch.error[0])
    for fid, switches in batch.graph_switches.items():
        stats = json.loads((switching_ros_run / "stats" / f"{fid}.json").read_text())
        assert stats["graph_switches"] == switches, fid
    ros = figures_from_metrics(json.loads((bag / "metrics.json").read_text()))
    mine = json.loads(json.dumps(team_figures(batch)))
    assert mine["leader"] == ros["leader"], "every leader figure, exactly"
    for fid, f in mine["followers"].items():
        for key in SPREAD_SWITCH:
            allowed = max(tolerance(key), MARGIN * SPREAD_SWITCH[key])
            ours, theirs = (6.0 if v is None else v for v in (f[key], ros["followers"][fid][key]))
            assert abs(ours - theirs) <= allowed + 1e-12, f"{fid}.{key}: offline {ours}, ROS {theirs}"
        offsets = np.subtract(f["final_offset"], ros["followers"][fid]["final_offset"])
        assert np.abs(offsets).max() <= MARGIN * 0.0791, f"{fid}.final_offset (measured spread 0.0702 m here)"
        assert "predicted_heading_lag" not in f and "predicted_heading_lag" not in ros["followers"][fid], "no one lag"


# -- the batch API over scenarios -----------------------------------------------------------------
def test_scenarios_that_differ_in_noise_share_a_batch_and_keep_their_order(tmp_path):
    import yaml

    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data["leader"]["gains"] = str(GAINS / "repaired.json")
    data["leader"].pop("synthesis")
    files = []
    for k, (seed, std) in enumerate([(1, 0.01), (2, 0.0), (3, 0.02)]):
        data["noise"] = {"position_std": std, "heading_std": std, "seed": seed}
        files.append(tmp_path / f"s{k}.yaml")
        files[-1].write_text(yaml.safe_dump(data))
    kanayama = dict(data, leader=dict(data["leader"], controller="kanayama"))
    files.append(tmp_path / "k.yaml")
    files[-1].write_text(yaml.safe_dump(kanayama))
    scenarios = [load_scenario(f) for f in files]
    runs = simulate_team_batch(scenarios, [1.0] * 4)
    assert [isinstance(run, TeamRun) for run in runs] == [True] * 4
    assert runs[0].batch is runs[1].batch is runs[2].batch and runs[3].batch is not runs[0].batch
    assert [run.index for run in runs] == [0, 1, 2, 0]
    for run, scenario in zip(runs, scenarios):
        alone = simulate_team(team_model(scenario, 1.0), [RunSpec()])
        assert_same_run(run.batch, run.index, alone)
    assert team_figures(runs[3])["leader"]["controller"] == "kanayama"


# -- bad inputs -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("runs", "words"),
    [
        (0, "runs: expected at least one run, got 0"),
        ([], "runs: expected at least one run, got none"),
        ("3", "runs: expected a number of runs or a sequence of RunSpec"),
        ([RunSpec(), {"noise_seed": 1}], "runs[1]: expected a RunSpec"),
        ([RunSpec(noise_seed=-1)], "runs[0].noise_seed"),
        ([RunSpec(), RunSpec(position_std=float("nan"))], "runs[1].position_std"),
        ([RunSpec(heading_std=-0.1)], "runs[0].heading_std"),
        ([RunSpec(neighbour_timeout=0.0)], "runs[0].neighbour_timeout"),
        ([RunSpec(), RunSpec(odom_delay=-0.1)], "runs[1].odom_delay: expected a number >= 0, got -0.1"),
        ([RunSpec(odom_delay={"follower_9": 0.1})], "runs[0].odom_delay.follower_9: unknown key"),
        ([RunSpec(odom_delay={"leader": "long"})], "runs[0].odom_delay.leader: expected a number >= 0, got 'long'"),
        ([RunSpec(disturbance=ActuatorDisturbance(slip=1.0))], "runs[0].disturbance.slip: expected a fraction below 1"),
        ([RunSpec(disturbance={"leader": {"skid": 0.1}})], "runs[0].disturbance.leader.skid: unknown key"),
        ([RunSpec(disturbance=0.1)], "runs[0].disturbance: expected an ActuatorDisturbance or a mapping"),
    ],
)
def test_bad_runs_are_clear_errors(runs, words):
    model = team_model(PAPER, duration=0.1)
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
        simulate_team(model, runs)


def test_a_kill_fault_is_refused_a_switching_graph_is_not():
    """A killed agent is the ROS path's alone (cmas run --respawn); a graph schedule is simulated."""
    faults = load_scenario(SCENARIOS / "paper-faults.yaml")
    with pytest.raises(ValueError, match="faults: the team offline does not simulate a killed agent"):
        team_model(faults, duration=1.0)
    assert team_model(SWITCHING, duration=1.0).switching and not team_model(PAPER, duration=1.0).switching


def test_bad_model_inputs_are_clear_errors():
    with pytest.raises(ScenarioError, match="--duration: expected at least one control period"):
        team_model(PAPER, duration=0.001)
    with pytest.raises(ValueError, match="controller: expected one of convex, kanayama"):
        team_model(PAPER, duration=1.0, controller="pid")
    with pytest.raises(ValueError, match="uncertified"):
        team_model(PAPER, duration=1.0, gains=str(GAINS / "paper-appendix.json"))
    batch = simulate_team(team_model(PAPER, duration=0.1), 1)
    with pytest.raises(IndexError, match="run 1: the batch holds runs 0..0"):
        team_figures(batch, 1)
    with pytest.raises(ValueError, match="durations: expected one per scenario"):
        simulate_team_batch([PAPER], [1.0, 2.0])
    with pytest.raises(ValueError, match="dt: expected a positive step"):
        TeamConsensus({"a": FollowerConsensus({}, 1.0)}, "L", 0.0)


# -- cmas offline --team --------------------------------------------------------------------------
def test_cmas_offline_team_prints_the_run_summary_and_json(capsys):
    assert offline_main(["--scenario", str(SCENARIOS / "paper.yaml"), "--team", "--duration", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("offline: paper: team of 6 robots, convex controller, 2.00 s")
    assert lines[1].startswith("offline: leader RMS error x ") and "(paper: 0.0145 m, 0.0261 m;" in lines[1]
    assert [line.split(":")[1].strip() for line in lines[2:]] == [f"follower_{i}" for i in range(1, 6)]
    figures = team_figures(simulate_team(team_model(PAPER, duration=2.0), 1))
    assert f"heading error {figures['followers']['follower_3']['final_heading_error']:+.4f} rad" in lines[4]
    assert offline_main(["--scenario", str(SCENARIOS / "paper.yaml"), "--team", "--duration", "2", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(json.dumps(figures))
    assert offline_main(["--scenario", str(SCENARIOS / "paper.yaml"), "--team", "--duration", "0.001"]) == 1
    assert "--duration: expected at least one control period" in capsys.readouterr().err
