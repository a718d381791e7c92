"""Impairments on the real DDS path (issue 12): a scenario's ``network:`` section, its bad inputs,
and lockstep runs whose followers' inbound layers drop, delay and duplicate the graph's states.

The runs are measured from their bags: each follower records its per-edge counts on
``/<follower>/diagnostics`` (diagnostic_msgs/DiagnosticArray), read here with rosbags (the
independent reader), and the counts are checked against the fates the core model draws for that
many messages (``cmas_common.fates.fates`` on the edge's stream): the node applies exactly
the model, message for message.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml
from support import REPO_ROOT, SCENARIOS, cmas_run, cmas_run_in_process, next_domain_id

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"
SECONDS = 10
#: The runs are in one process: the same nodes and topics as processes (tests/tools/test_layouts.py), less CPU.
ONE_PROCESS = ("--layout", "one-process")


def scenario_file(folder: Path, network: dict | None, **safety) -> Path:
    """The paper scenario with ``network`` (and ``safety`` values) as a file in ``folder``."""
    data = yaml.safe_load(PAPER.read_text())
    data["name"] = "impaired"
    if network is not None:
        data["network"] = network
    data["safety"].update(safety)
    path = folder / "impaired.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def bag_reports(bag: Path) -> tuple[dict[str, dict], dict[str, int]]:
    """From the bag, with rosbags: the last report of each edge ({"source->target": values}) and
    the number of messages of each topic."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = REPO_ROOT / "ros2_ws" / "src" / "cmas_msgs" / "msg"
    for name in ("AgentState", "TrackingError"):
        typestore.register(get_types_from_msg((msg_dir / f"{name}.msg").read_text(), f"cmas_msgs/msg/{name}"))
    last: dict[str, tuple[float, dict]] = {}
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=typestore) as reader:
        for connection, _, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.msgtype != "diagnostic_msgs/msg/DiagnosticArray":
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                edge = f"{values['source']}->{values['target']}"
                if edge not in last or t >= last[edge][0]:
                    last[edge] = (t, values)
    return {edge: values for edge, (_, values) in last.items()}, counts


def predicted(network: dict, source: str, target: str, offered: int):
    """The fates the model gives the first ``offered`` states of an edge."""
    from cmas_common.fates import draw_stream, fates
    from cmas_common.fields import Fields
    from cmas_common.impairments import NetworkSpec

    spec = NetworkSpec.from_fields(Fields("", "network", network))
    return fates(spec.channel(source, target), draw_stream(spec.seed, source, target, offered))


# -- the section and the parameters --------------------------------------------------------------------
@pytest.mark.ros
def test_the_network_section_reaches_each_follower_as_the_channels_of_the_edges_it_hears(tmp_path):
    from cmas_common.impairments import channels_from_parameters
    from cmas_tools.launch.parameters import as_parameter_overrides, expected_graph, node_parameters, topics_of
    from cmas_tools.scenario import load_scenario

    lossy = load_scenario("paper-lossy")
    assert lossy.network is not None and lossy.network.graph_edges == tuple(lossy.graph_edges)
    params = node_parameters(lossy, tmp_path, None, lossy.duration)
    for f in lossy.followers:
        values = params[f"/{f.id}/controller"]["ros__parameters"]
        flat = {p.name: p.value for p in as_parameter_overrides(values)}  # as rclpy holds them
        network = {k.removeprefix("network."): v for k, v in flat.items() if k.startswith("network.")}
        seed, channels = channels_from_parameters(network)
        assert seed == lossy.network.seed
        assert channels == {s: lossy.network.channel(s, f.id) for s in lossy.sources_of(f.id)}
        assert values["diagnostics_readers"] == 1
    assert params["/follower_1/controller"]["ros__parameters"]["network"]["from"]["leader"]["loss"] == {
        "model": "bernoulli",
        "p": 0.3,
    }
    reports = [f"/{f.id}/diagnostics" for f in lossy.followers]
    assert set(reports) <= set(topics_of(lossy)) and all(expected_graph(lossy)[t] == (1, 1) for t in reports)

    clean = load_scenario(PAPER)
    assert clean.network is None
    clean_params = node_parameters(clean, tmp_path, None, clean.duration)
    assert not any("network" in v["ros__parameters"] for v in clean_params.values())
    assert not any(t.endswith("/diagnostics") for t in topics_of(clean)), "a clean run records what it did"


# -- bad inputs: one line, exit 1, nothing written ----------------------------------------------------------
BAD = {
    "network-loss-p-above-one": (
        {"edges": [{"from": "leader", "to": "follower_1", "loss": {"model": "bernoulli", "p": 1.3}}]},
        {},
        "network.edges[0].loss.p: expected a probability in [0, 1], got 1.3",
    ),
    "network-unknown-delay-model": (
        {"default": {"delay": {"model": "gaussian", "mean": 0.1}}},
        {},
        "network.default.delay.model: expected one of none, fixed, uniform, got 'gaussian'",
    ),
    "network-edge-not-in-graph": (
        {"edges": [{"from": "follower_3", "to": "follower_1", "loss": {"model": "bernoulli", "p": 0.3}}]},
        {},
        "network.edges[0]: follower_3 -> follower_1 is not an edge of the graph (edges: leader -> follower_1, "
        "leader -> follower_2, follower_1 -> follower_3, follower_1 -> follower_4, follower_2 -> follower_5)",
    ),
    "network-delay-beyond-timeout": (
        {"edges": [{"from": "follower_2", "to": "follower_5", "delay": {"model": "fixed", "value": 0.5}}]},
        {"neighbour_timeout": 0.5},
        "network: edge follower_2 -> follower_5 delays states up to 0.5 s, and a follower holds a state up to one "
        "control period (0.02 s) longer: expected safety.neighbour_timeout above 0.52 s, got 0.5 s",
    ),
    "network-gilbert-elliott-incomplete": (
        {"default": {"loss": {"model": "gilbert_elliott", "p_good_to_bad": 0.1, "p_bad_to_good": 0.3}}},
        {},
        "network.default.loss.loss_in_good: missing",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_network_section_is_refused_in_one_line(tmp_path, case, capsys):
    network, safety, words = BAD[case]
    scenario = scenario_file(tmp_path, network, **safety)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = cmas_run_in_process(
        capsys, tmp_path / "out", "--scenario", scenario, "--domain-id", next_domain_id()
    )  # refused before any ROS traffic
    assert result.returncode == 1, result.stdout + result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"cmas run: error: {scenario}: {words}"), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing written"


# -- runs ------------------------------------------------------------------------------------------------------
LOSSY = {"seed": 3, "edges": [{"from": "leader", "to": "follower_1", "loss": {"model": "bernoulli", "p": 0.3}}]}


@pytest.mark.ros
@pytest.mark.processes
def test_30_percent_loss_on_one_edge_delivers_30_percent_less_and_the_team_converges(tmp_path, domain_id):
    out = tmp_path / "run"
    result = cmas_run(
        out,
        "--scenario",
        scenario_file(tmp_path, LOSSY),
        "--duration",
        SECONDS,
        "--speed",
        0,
        "--domain-id",
        domain_id,
        *ONE_PROCESS,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    reports, counts = bag_reports(out / "bag")
    assert set(reports) == {"leader->follower_1", "leader->follower_2"} | {
        f"{j}->{i}"
        for j, i in [("follower_1", "follower_3"), ("follower_1", "follower_4"), ("follower_2", "follower_5")]
    }
    lossy = reports["leader->follower_1"]
    offered, delivered = int(lossy["offered"]), int(lossy["delivered"])
    sent = counts["/leader/state"]
    assert sent - 2 <= offered <= sent, "the follower was offered every leader state DDS carried (the bag's count)"
    loss = 1.0 - delivered / offered
    assert 0.25 <= loss <= 0.35, f"{offered} offered, {delivered} delivered: {loss:.1%} lost"
    assert delivered == predicted(LOSSY, "leader", "follower_1", offered).delivered.sum(), "exactly the model's fates"
    for edge, values in reports.items():
        if edge != "leader->follower_1":
            assert values["dropped"] == "0" and values["delivered"] == values["offered"], edge
    # metrics.json says the same, and the team still converges
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]
    edge = metrics["network"]["edges"]["leader->follower_1"]
    assert (edge["offered"], edge["delivered"], edge["source_states_recorded"]) == (offered, delivered, sent)
    assert edge["loss_fraction"] == pytest.approx(loss)
    for fid, f in metrics["followers"].items():
        assert abs(f["final_speed_error"]) < 0.01, (fid, f["final_speed_error"])
    assert metrics["followers"]["follower_1"]["unhealthy_steps"] <= 2, "never stale: at most the start-up wait"


DELAYED = {
    "seed": 8,
    "default": {"delay": {"model": "uniform", "low": 0.0, "high": 0.1}, "duplicate": 0.05},
    "edges": [
        {
            "from": "follower_2",
            "to": "follower_5",
            "loss": {
                "model": "gilbert_elliott",
                "p_good_to_bad": 0.02,
                "p_bad_to_good": 0.3,
                "loss_in_good": 0.0,
                "loss_in_bad": 0.8,
            },
        }
    ],
}


@pytest.mark.ros
@pytest.mark.processes
def test_a_run_with_delays_duplicates_and_bursts_is_complete_and_reported(tmp_path, domain_id):
    out = tmp_path / "run"
    result = cmas_run(
        out,
        "--scenario",
        scenario_file(tmp_path, DELAYED),
        "--duration",
        SECONDS,
        "--speed",
        0,
        "--domain-id",
        domain_id,
        *ONE_PROCESS,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run: status: complete" in result.stdout, "an impaired run is a nominal experiment"
    reports, _ = bag_reports(out / "bag")
    metrics = json.loads((out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete" and set(metrics["network"]["edges"]) == set(reports)
    for name, values in reports.items():
        source, target = name.split("->")
        fate = predicted(DELAYED, source, target, int(values["offered"]))
        assert int(values["delivered"]) == fate.delivered.sum() and int(values["duplicated"]) == fate.duplicated.sum()
        p50, p99 = float(values["delay_p50"]), float(values["delay_p99"])
        assert 0.03 < p50 < 0.07 and 0.09 < p99 <= 0.1, (name, p50, p99)
        assert metrics["network"]["edges"][name]["delay_p99"] == p99
    assert sum(int(v["duplicated"]) for v in reports.values()) > 0
    assert int(reports["follower_2->follower_5"]["dropped"]) > 0
    for fid, f in metrics["followers"].items():
        assert abs(f["final_speed_error"]) < 0.01, (fid, f["final_speed_error"])
    summary = (out / "bag" / "metrics.json").parent
    assert summary.is_dir()
    report = subprocess.run(
        [str(CMAS), "report", str(out / "bag"), "--out", str(tmp_path / "report")], capture_output=True, text=True
    )
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "report" / "summary.md").read_text()
    assert "## Network" in text and "| follower_2 → follower_5 |" in text
    check = subprocess.run(
        [str(CMAS), "replay", str(out / "bag"), "--check-controller"], capture_output=True, text=True, timeout=120
    )  # each follower's inbound layer rebuilt from its parameters: every state it applied, when
    assert check.returncode == 0 and "not checked" not in check.stdout, check.stdout + check.stderr
