"""cmas_common.impairments: loss, delay and duplication models, their draws, the channel of one edge."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from cmas_common.fates import (
    DRAWS_PER_MESSAGE,
    draw_stream,
    fates,
    gilbert_elliott_loss,
    gilbert_elliott_stationary_loss,
    stream_seed,
)
from cmas_common.fields import FieldError, Fields
from cmas_common.impairments import (
    ChannelSpec,
    Delay,
    EdgeChannel,
    Loss,
    NetworkSpec,
    ReleaseQueue,
    channels_from_parameters,
)


class DemoError(FieldError):
    """A caller's error class (a scenario's ScenarioError in cmas_tools)."""


def channel(data) -> ChannelSpec:
    return ChannelSpec.from_fields(Fields("net.yaml", "network.default", data, error=DemoError))


def network(data, edges=(("leader", "follower_1"), ("follower_1", "follower_3"))) -> NetworkSpec:
    return NetworkSpec.from_fields(Fields("net.yaml", "network", data, error=DemoError), edges)


BERNOULLI_30 = ChannelSpec(loss=Loss("bernoulli", p=0.3))
GE = Loss("gilbert_elliott", p_good_to_bad=0.05, p_bad_to_good=0.25, loss_in_good=0.01, loss_in_bad=0.8)


# -- the draws ----------------------------------------------------------------------------------------
def test_one_row_at_a_time_draws_the_rows_of_one_batch():
    seed = stream_seed(7, "leader", "follower_1")
    batch = np.random.default_rng(seed).random((500, DRAWS_PER_MESSAGE))
    rng = np.random.default_rng(seed)
    rows = np.vstack([rng.random((1, DRAWS_PER_MESSAGE)) for _ in range(500)])
    assert np.array_equal(rows, batch)
    assert np.array_equal(draw_stream(7, "leader", "follower_1", 500), batch)


def test_stream_seeds_are_stable_across_processes_and_differ_by_edge_kind_and_seed():
    here = stream_seed(3, "follower_1", "follower_3")
    code = "from cmas_common.fates import stream_seed; print(stream_seed(3, 'follower_1', 'follower_3'))"
    for hash_seed in ("0", "12345"):  # Python's own hash() would change with PYTHONHASHSEED
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": hash_seed},
        )
        assert out.returncode == 0, out.stderr
        assert int(out.stdout) == here
    others = {
        stream_seed(4, "follower_1", "follower_3"),
        stream_seed(3, "follower_3", "follower_1"),
        stream_seed(3, "follower_1", "follower_3", kind="odom"),
        stream_seed(3, "follower_1", "follower_2"),
    }
    assert here not in others and len(others) == 4
    assert 0 <= here < 2**63


# -- loss ---------------------------------------------------------------------------------------------
def test_bernoulli_loss_rate_is_p_within_binomial_tolerance():
    n = 200_000
    f = fates(BERNOULLI_30, draw_stream(1, "a", "b", n))
    rate = 1.0 - f.delivered.mean()
    assert abs(rate - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    assert not f.duplicated.any() and not f.bad.any()


def test_gilbert_elliott_loses_its_stationary_rate_in_bursts():
    runs, n = 200, 2000
    draws = np.random.default_rng(11).random((runs, n, DRAWS_PER_MESSAGE))
    f = fates(ChannelSpec(loss=GE), draws)
    formula = float(gilbert_elliott_stationary_loss(0.05, 0.25, 0.01, 0.8))
    assert formula == pytest.approx((0.25 * 0.01 + 0.05 * 0.8) / 0.3)
    per_run = 1.0 - f.delivered[:, n // 10 :].mean(axis=1)  # past the start in the good state
    assert abs(per_run.mean() - formula) < 4 * per_run.std() / np.sqrt(runs)
    bad_share = f.bad[:, n // 10 :].mean()
    assert abs(bad_share - 0.05 / 0.30) < 0.01
    # bursty: a loss follows a loss far more often than the mean rate
    lost = ~f.delivered
    after_loss = lost[:, 1:][lost[:, :-1]].mean()
    assert after_loss > 2 * formula


def test_gilbert_elliott_vectorised_over_runs_equals_each_run_alone_and_carries_its_state():
    draws = np.random.default_rng(5).random((3, 400, DRAWS_PER_MESSAGE))
    together = fates(ChannelSpec(loss=GE), draws)
    for r in range(3):
        alone = fates(ChannelSpec(loss=GE), draws[r])
        assert np.array_equal(alone.delivered, together.delivered[r])
        first, second = fates(ChannelSpec(loss=GE), draws[r, :150]), None
        second = fates(ChannelSpec(loss=GE), draws[r, 150:], bad=first.bad[-1])
        assert np.array_equal(np.concatenate([first.delivered, second.delivered]), alone.delivered)


def test_gilbert_elliott_parameters_broadcast_over_leading_dimensions():
    """A sweep passes one parameter per run: (runs, 1)-shaped loss rates against (runs, n) draws."""
    u = np.random.default_rng(2).random((2, 5000, 2))
    lost, _ = gilbert_elliott_loss(u[..., 0], u[..., 1], 0.0, 0.5, np.array([0.1, 0.6]), 1.0)
    rates = lost.mean(axis=1)
    assert rates[0] == pytest.approx(0.1, abs=0.02) and rates[1] == pytest.approx(0.6, abs=0.02)


def test_a_chain_that_never_moves_stays_good():
    assert gilbert_elliott_stationary_loss(0.0, 0.0, 0.02, 0.9) == pytest.approx(0.02)
    assert Loss(
        "gilbert_elliott", p_good_to_bad=0.0, p_bad_to_good=0.0, loss_in_good=0.02, loss_in_bad=0.9
    ).mean == pytest.approx(0.02)


# -- delay and duplication ------------------------------------------------------------------------------
def test_fixed_and_uniform_delays():
    draws = draw_stream(0, "a", "b", 50_000)
    fixed = fates(ChannelSpec(delay=Delay("fixed", value=0.12)), draws)
    assert np.all(fixed.delay == 0.12) and fixed.delivered.all()
    uniform = fates(ChannelSpec(delay=Delay("uniform", low=0.05, high=0.25)), draws)
    assert uniform.delay.min() >= 0.05 and uniform.delay.max() < 0.25
    assert uniform.delay.mean() == pytest.approx(0.15, abs=0.002)
    assert np.histogram(uniform.delay, bins=10, range=(0.05, 0.25))[0].min() > 0.09 * len(draws)
    assert np.all(fates(ChannelSpec(), draws).delay == 0.0)


def test_duplicates_come_at_their_rate_with_a_delay_of_their_own():
    draws = draw_stream(9, "a", "b", 100_000)
    spec = ChannelSpec(Delay("uniform", low=0.0, high=0.2), Loss("bernoulli", p=0.3), duplicate=0.1)
    f = fates(spec, draws)
    assert not (f.duplicated & ~f.delivered).any(), "a lost message is not duplicated"
    assert f.duplicated.mean() == pytest.approx(0.7 * 0.1, abs=4 * np.sqrt(0.07 * 0.93 / len(draws)))
    copies = f.copy_delay[f.duplicated]
    assert copies.min() >= 0.0 and copies.max() < 0.2 and copies.mean() == pytest.approx(0.1, abs=0.005)
    assert abs(np.corrcoef(copies, f.delay[f.duplicated])[0, 1]) < 0.05, "independent of the original's delay"
    fixed = fates(ChannelSpec(Delay("fixed", value=0.1), duplicate=0.5), draws)
    assert np.array_equal(fixed.copy_delay[fixed.duplicated], fixed.delay[fixed.duplicated])


# -- one edge -----------------------------------------------------------------------------------------
def test_an_edge_channel_gives_the_fates_of_the_whole_stream_and_counts_them():
    spec = ChannelSpec(Delay("uniform", low=0.02, high=0.3), GE, duplicate=0.05)
    n = 3000
    batch = fates(spec, draw_stream(4, "follower_1", "follower_3", n))
    edge = EdgeChannel(spec, 4, "follower_1", "follower_3")
    stamps = 0.02 * np.arange(n)
    releases = [edge.offer(s) for s in stamps]
    assert [len(r) for r in releases] == list(batch.delivered.astype(int) + batch.duplicated.astype(int))
    kept = batch.delivered
    assert np.allclose([r[0] for r in releases if r], stamps[kept] + batch.delay[kept], rtol=0, atol=1e-12)
    copies = [r[1] for r in releases if len(r) == 2]
    assert np.allclose(copies, stamps[batch.duplicated] + batch.copy_delay[batch.duplicated], rtol=0, atol=1e-12)
    stats = edge.stats()
    assert stats["offered"] == n and stats["delivered"] == int(kept.sum())
    assert stats["dropped"] == n - int(kept.sum()) and stats["duplicated"] == int(batch.duplicated.sum())
    assert stats["delay_p50"] == pytest.approx(np.percentile(batch.delay[kept], 50))
    assert stats["delay_p99"] == pytest.approx(np.percentile(batch.delay[kept], 99))
    assert (stats["source"], stats["target"], stats["kind"]) == ("follower_1", "follower_3", "state")


@pytest.mark.parametrize("loss", [Loss("bernoulli", p=0.3), GE], ids=["bernoulli", "gilbert-elliott"])
def test_a_silence_window_over_a_lossy_edge_keeps_the_streams_fates_and_counts_each_message_once(loss):
    """A silenced message still consumes its row of draws (and moves the Gilbert–Elliott chain):
    every message outside the windows gets exactly the fates of the whole stream; it is counted
    ``silenced``, never ``dropped``: offered = delivered + dropped + silenced, each by itself."""
    windows = ((1.0, 2.0), (3.0, 3.5))  # [start, end): 1.0 and 3.0 silenced, 2.0 and 3.5 not
    spec = ChannelSpec(Delay("uniform", low=0.0, high=0.05), loss, duplicate=0.1, silence=windows)
    n = 250  # stamps 0 .. 4.98 s
    stamps = np.arange(n) / 50.0
    stream = fates(spec, draw_stream(6, "follower_1", "follower_3", n))
    quiet = np.array([any(a <= s < b for a, b in windows) for s in stamps])
    assert quiet.sum() == 50 + 25 and quiet[50] and not quiet[100] and quiet[150] and not quiet[175]
    assert (~stream.delivered & quiet).any() and (stream.delivered & quiet).any(), "the windows hold both fates"
    edge = EdgeChannel(spec, 6, "follower_1", "follower_3")
    releases = [edge.offer(float(s)) for s in stamps]
    kept = stream.delivered & ~quiet
    assert [len(r) for r in releases] == list(kept.astype(int) + (stream.duplicated & ~quiet).astype(int))
    assert np.array_equal([r[0] for r in releases if r], stamps[kept] + stream.delay[kept])
    assert edge.bad == bool(stream.bad[-1]), "the chain moved through the silence"
    stats = edge.stats()
    assert stats["offered"] == n
    assert stats["silenced"] == int(quiet.sum())
    assert stats["dropped"] == int((~stream.delivered & ~quiet).sum())
    assert stats["delivered"] == int(kept.sum())
    assert stats["delivered"] + stats["dropped"] + stats["silenced"] == stats["offered"]


def test_a_silent_edge_reports_no_delay_and_an_ideal_one_passes_everything_on_time():
    assert EdgeChannel(BERNOULLI_30, 0, "a", "b").stats()["delay_p50"] is None
    ideal = EdgeChannel(ChannelSpec(), 0, "a", "b")
    assert [ideal.offer(0.02 * k) for k in range(5)] == [[0.02 * k] for k in range(5)]
    assert ChannelSpec().ideal and not BERNOULLI_30.ideal and ChannelSpec(loss=Loss("bernoulli", p=0.0)).ideal


def test_the_release_queue_applies_due_messages_in_release_order_so_late_ones_reorder():
    q = ReleaseQueue()
    q.push(1.30, "j", "old")  # stamped 1.0, delayed 0.3
    q.push(1.12, "j", "new")  # stamped 1.1, delayed 0.02: overtakes it
    q.push(1.12, "k", "tie")
    q.push(1.1 + 0.2, "k", "at t")  # 1.3000000000000003 is due at t = 1.3
    assert q.due(1.10) == [] and len(q) == 4
    assert q.due(1.12) == [("j", "new"), ("k", "tie")]
    assert q.due(1.3) == [("j", "old"), ("k", "at t")], "the old one comes last: it overwrites the new"
    assert len(q) == 0


# -- the section, its errors, and the parameters -------------------------------------------------------------
def test_a_network_section_with_defaults_and_overrides():
    spec = network(
        {
            "seed": 5,
            "default": {"delay": {"model": "uniform", "low": 0.0, "high": 0.1}},
            "edges": [{"from": "leader", "to": "follower_1", "loss": {"model": "bernoulli", "p": 0.3}}],
        }
    )
    assert spec.seed == 5
    lossy = spec.channel("leader", "follower_1")
    assert lossy.loss == Loss("bernoulli", p=0.3) and lossy.delay == Delay("uniform", low=0.0, high=0.1)
    assert spec.channel("follower_1", "follower_3") == spec.default and spec.default.loss.model == "none"
    assert spec.max_delay() == 0.1 and spec.sources_of("follower_1") == ["leader"]
    assert network({}) == NetworkSpec(graph_edges=(("leader", "follower_1"), ("follower_1", "follower_3")))


def test_the_parameters_of_a_node_give_back_its_channels_flattened_as_ros_does():
    spec = network(
        {
            "seed": 3,
            "default": {"duplicate": 0.1},
            "edges": [{"from": "leader", "to": "follower_1", "loss": GE.as_dict()}],
        }
    )
    nested = spec.parameters("follower_1", ["leader"])
    flat: dict = {}

    def walk(prefix, value):
        for k, v in value.items():
            walk(f"{prefix}{k}.", v) if isinstance(v, dict) else flat.__setitem__(f"{prefix}{k}", v)

    walk("", nested)
    assert "from.leader.loss.p_good_to_bad" in flat
    assert channels_from_parameters(flat) == (3, {"leader": spec.channel("leader", "follower_1")})
    assert channels_from_parameters(nested) == channels_from_parameters(flat)


BAD = [
    (
        {"delay": {"model": "gamma"}},
        "net.yaml: network.default.delay.model: expected one of none, fixed, uniform, got 'gamma'",
    ),
    ({"delay": {"model": "fixed"}}, "net.yaml: network.default.delay.value: missing"),
    (
        {"delay": {"model": "fixed", "value": -0.1}},
        "net.yaml: network.default.delay.value: expected a number >= 0, got -0.1",
    ),
    (
        {"delay": {"model": "fixed", "value": 0.1, "low": 0}},
        "net.yaml: network.default.delay.low: unknown key; allowed: model, value",
    ),
    (
        {"delay": {"model": "uniform", "low": 0.3, "high": 0.1}},
        "net.yaml: network.default.delay.high: expected high >= low (0.3 s), got 0.1",
    ),
    ({"delay": 0.1}, "net.yaml: network.default.delay: expected a mapping, got float"),
    (
        {"loss": {"model": "bernoulli", "p": 1.5}},
        "net.yaml: network.default.loss.p: expected a probability in [0, 1], got 1.5",
    ),
    (
        {"loss": {"model": "bernoulli", "p": "30%"}},
        "net.yaml: network.default.loss.p: expected a number >= 0, got '30%'",
    ),
    (
        {"loss": {"model": "gilbert_elliott", "p_good_to_bad": 0.1}},
        "net.yaml: network.default.loss.p_bad_to_good: missing",
    ),
    ({"loss": {"p": 0.1}}, "net.yaml: network.default.loss.model: missing"),
    ({"duplicate": 2}, "net.yaml: network.default.duplicate: expected a probability in [0, 1], got 2"),
    (
        {"dupliate": 0.1},
        "net.yaml: network.default.dupliate: unknown key (did you mean 'duplicate'?); allowed: delay, loss, duplicate",
    ),
]


@pytest.mark.parametrize(("data", "message"), BAD, ids=[m.split(": ", 1)[1].split(":")[0] for _, m in BAD])
def test_a_bad_channel_is_one_error_naming_file_field_expected_and_got(data, message):
    with pytest.raises(DemoError) as caught:
        channel(data)
    assert str(caught.value) == message


BAD_NETWORK = [
    ({"seed": -1}, "net.yaml: network.seed: expected a whole number in 0..9223372036854775807, got -1"),
    (
        {"edges": [{"from": "follower_3", "to": "follower_1"}]},
        "net.yaml: network.edges[0]: follower_3 -> follower_1 is not an edge of the graph (edges: leader -> follower_1, follower_1 -> follower_3)",
    ),
    (
        {"edges": [{"from": "leader", "to": "follower_1"}] * 2},
        "net.yaml: network.edges[1]: leader -> follower_1 is given twice",
    ),
    ({"edges": [{"to": "follower_1"}]}, "net.yaml: network.edges[0].from: missing"),
    ({"edges": {"from": "leader"}}, "net.yaml: network.edges: expected a list, got dict"),
    (
        {"edges": [{"from": "leader", "to": "follower_1", "los": {}}]},
        "net.yaml: network.edges[0].los: unknown key (did you mean 'loss'?); allowed: from, to, delay, loss, duplicate",
    ),
    (
        {"default": {"loss": {"model": "bernoulli", "p": 0.1}}, "sed": 1},
        "net.yaml: network.sed: unknown key (did you mean 'seed'?); allowed: seed, default, edges",
    ),
]


@pytest.mark.parametrize(("data", "message"), BAD_NETWORK, ids=[f"network-{k}" for k in range(len(BAD_NETWORK))])
def test_a_bad_network_section_is_one_error_naming_the_edge(data, message):
    with pytest.raises(DemoError) as caught:
        network(data)
    assert str(caught.value) == message


def test_bad_draws_are_refused():
    with pytest.raises(ValueError, match=r"draws: expected shape \(\.\.\., n, 4\), got \(10,\)"):
        fates(ChannelSpec(), np.zeros(10))


def test_each_draw_column_decides_what_the_docs_say():
    """LOSS decides a loss, TRANSITION the Gilbert–Elliott move, DELAY the delay, DUPLICATE a copy."""
    from cmas_common.fates import DELAY, DUPLICATE, LOSS, TRANSITION

    spec = ChannelSpec(Delay("uniform", low=0.0, high=1.0), Loss("bernoulli", p=0.5), duplicate=0.5)
    row = np.full((1, DRAWS_PER_MESSAGE), 0.9)
    f = fates(spec, row)
    assert f.delivered[0] and f.delay[0] == 0.9 and not f.duplicated[0]
    row[0, LOSS], row[0, DELAY], row[0, DUPLICATE] = 0.6, 0.25, 0.2
    f = fates(spec, row)
    assert f.delivered[0] and f.delay[0] == 0.25 and f.duplicated[0] and f.copy_delay[0] == pytest.approx(0.4)
    row[0, LOSS] = 0.1
    assert not fates(spec, row).delivered[0]
    ge = ChannelSpec(
        loss=Loss("gilbert_elliott", p_good_to_bad=0.5, p_bad_to_good=0.5, loss_in_good=0.0, loss_in_bad=1.0)
    )
    row[0, LOSS], row[0, TRANSITION] = 0.5, 0.4  # moves to bad, where every message is lost
    assert not fates(ge, row).delivered[0] and fates(ge, row).bad[0]
    row[0, TRANSITION] = 0.6  # stays good
    assert fates(ge, row).delivered[0] and not fates(ge, row).bad[0]


def test_an_edge_report_reads_back_as_it_was_written():
    from cmas_common.impairments import report_from_values, report_values

    edge = EdgeChannel(ChannelSpec(Delay("uniform", low=0.0, high=0.3)), 2, "leader", "follower_1")
    for k in range(100):
        edge.offer(0.02 * k)
    stats = edge.stats() | {"applied": 97}
    pairs = report_values(stats)
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in pairs)
    assert report_from_values(pairs) == stats
    empty = EdgeChannel(ChannelSpec(), 2, "leader", "follower_1").stats()
    assert report_from_values(report_values(empty)) == empty


# -- the actuators ------------------------------------------------------------------------------------------
def test_an_actuator_disturbance_scales_by_the_slip_then_adds_the_bias():
    from cmas_common.impairments import ActuatorDisturbance, disturb_command

    v, omega = disturb_command(0.2, 0.1, v_bias=0.01, omega_bias=-0.02, slip=0.1, omega_slip=0.5)
    assert float(v) == pytest.approx(0.9 * 0.2 + 0.01) and float(omega) == pytest.approx(0.5 * 0.1 - 0.02)
    assert disturb_command(0.2, 0.1) == (0.2, 0.1), "no disturbance: the command itself"
    slips = np.array([[0.0], [0.2]])  # two runs, three robots: broadcast
    v, _ = disturb_command(np.array([0.1, 0.2, 0.3]), np.zeros(3), slip=slips)
    assert v.shape == (2, 3) and np.allclose(v[1], 0.8 * np.array([0.1, 0.2, 0.3]))
    d = ActuatorDisturbance.from_fields(Fields("s.yaml", "disturbance", {"slip": 0.1, "omega_bias": 0.05}))
    assert d.apply(1.0, 0.0) == pytest.approx((0.9, 0.05)) and not d.none and ActuatorDisturbance().none
    with pytest.raises(DemoError, match=r"s.yaml: disturbance.slip: expected a fraction below 1 .*got 1.0"):
        ActuatorDisturbance.from_fields(Fields("s.yaml", "disturbance", {"slip": 1.0}, error=DemoError))
    with pytest.raises(DemoError, match=r"disturbance.sip: unknown key \(did you mean 'slip'\?\)"):
        ActuatorDisturbance.from_fields(Fields("s.yaml", "disturbance", {"sip": 0.1}, error=DemoError))
