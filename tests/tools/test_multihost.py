"""``cmas run --hosts FILE``: a run over several machines (cmas_tools.launch.hosts, docs/multihost.md).

The hosts file and each host's plan are checked without ROS. The runs put three "machines" on this
one: network namespaces made by the test (``ip netns add``), each with one veth end on a bridge
that lives in a fourth namespace, addresses 10.231.0.1-3/24 that exist only inside them, and no
route anywhere else: nothing the runs send can leave them. The simulator and the recorder run in
the first, the leader in the second, the five followers in the third, each started as ``ip netns
exec NS cmas run --hosts FILE ...`` (the same command on every host; each finds its host by its
address), discovering each other through ``ROS_STATIC_PEERS`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no multicast). The bag is compared with the
single-host run of the same scenario and duration: the same topics, types and message counts,
every node's statistics, and the clock and the leader (odometry, commands, tracking error, state)
bit for bit. The followers take their neighbours' states as they arrive (follower_node.py): which
control step first sees the leader's state depends on delivery order, which differs between one
process and three machines, so their values are not compared bit for bit (their counts are). The
namespaces are deleted in every case; without root, ``ip`` or namespaces the runs are skipped.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from support import REPO_ROOT, SCENARIOS, next_domain_id

from cmas_tools.launch import hosts_file as hosts_file_module
from cmas_tools.launch.domains import Domain
from cmas_tools.launch.hosts import HostsRun, configure, local_plans
from cmas_tools.launch.hosts_file import HostsError, load_hosts
from cmas_tools.launch.processes import RECORDER, SIMULATOR
from cmas_tools.scenario import ScenarioError, load_scenario
from cmas_tools.usage import DOMAIN_FROM_DEFAULT, DOMAIN_FROM_ENVIRONMENT, DOMAIN_FROM_OPTION, UsageError

PAPER = SCENARIOS / "paper.yaml"
CMAS = REPO_ROOT / "scripts" / "cmas"
EXAMPLE = REPO_ROOT / "ros2_ws" / "src" / "cmas_tools" / "config" / "hosts-example.yaml"
DURATION = 3.0
SUBNET = "10.231.0"
HOSTS = {"base": ("sim", None), "lead": ("lead", ["leader"]), "team": ("team", "others")}  # name: (netns, robots)


def hosts_file(folder: Path, domain: int | None, **changes) -> Path:
    data: dict = {"main": "base", "hosts": {}}
    if domain is not None:
        data["domain_id"] = domain
    for k, (name, (_, robots)) in enumerate(HOSTS.items()):
        data["hosts"][name] = {"address": f"{SUBNET}.{k + 1}", **({"robots": robots} if robots else {})}
    data.update(changes)
    path = folder / "hosts.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# -- the hosts file and each host's plan (no ROS traffic) ------------------------------------
def test_the_example_hosts_file_is_valid_and_places_every_node_once():
    hosts = load_hosts(EXAMPLE)
    scenario = load_scenario(PAPER)
    nodes = hosts.nodes(scenario)
    every = [RECORDER, SIMULATOR, *(f"/{r}/controller" for r in scenario.robot_ids)]
    assert sorted(n for held in nodes.values() for n in held) == sorted(every)
    assert nodes[hosts.main.name] == (RECORDER, SIMULATOR)
    assert hosts.discovery_range == "LOCALHOST" and hosts.domain_id == 42
    for host in hosts.hosts:  # the other hosts' addresses, never its own
        peers = hosts.static_peers(host).split(";")
        assert sorted(peers) == sorted(h.address for h in hosts.hosts if h is not host)
        for layout in ("per-robot", "one-process"):
            plans = local_plans(HostsRun(hosts, host), scenario, layout)
            assert sorted(n for p in plans for n in p.nodes) == sorted(nodes[host.name]), (host, layout)
            alone = {"per-robot": len(nodes[host.name]), "one-process": 2 if host.main else 1}[layout]
            assert len(plans) == alone, "the main host's recorder in a process of its own, stopped last"
            assert not host.main or [p.nodes for p in plans if p.holds_recorder] == [(RECORDER,)]


BAD_FILES = {  # change to the test's file: words of the one error
    "unknown key": ({"domian_id": 3}, "domian_id: unknown key (did you mean 'domain_id'?)"),
    "main not a host": ({"main": "nowhere"}, "main: expected one of the hosts (base, lead, team), got 'nowhere'"),
    "one host": ({"hosts": {"base": {"address": "10.0.0.1"}}}, "hosts: expected at least two hosts"),
    "bad address": (
        {"hosts": {"base": {"address": "10.0.0.1; rm"}, "x": {"address": "10.0.0.2", "robots": "others"}}},
        "hosts.base.address: expected an IP address or a host name, got '10.0.0.1; rm'",
    ),
    "same address": (
        {"hosts": {"base": {"address": "10.0.0.1"}, "x": {"address": "10.0.0.1", "robots": "others"}}},
        "hosts.x.address: 10.0.0.1 is host base's already (one host per machine)",
    ),
    "host runs nothing": (
        {"hosts": {"base": {"address": "10.0.0.1"}, "x": {"address": "10.0.0.2"}}},
        "hosts.x.robots: expected the robots this host runs (a list, or others): it runs nothing",
    ),
    "others twice": (
        {
            "hosts": {
                "base": {"address": "10.0.0.1", "robots": "others"},
                "x": {"address": "10.0.0.2", "robots": "others"},
            }
        },
        "hosts.x.robots: robots: others on one host only (host base has it)",
    ),
    "bad range": ({"discovery_range": "OFF"}, "discovery_range: expected one of LOCALHOST, SUBNET, got 'OFF'"),
    "domain out of range": ({"domain_id": 200}, "domain_id:"),
}


@pytest.mark.parametrize("case", list(BAD_FILES), ids=lambda c: c.replace(" ", "-"))
def test_a_bad_hosts_file_is_one_error_naming_file_and_field(tmp_path, case):
    change, words = BAD_FILES[case]
    path = hosts_file(tmp_path, 7, **change)
    with pytest.raises(HostsError) as error:
        load_hosts(path)
    assert str(error.value).startswith(f"{path}: ") and words in str(error.value), str(error.value)


@pytest.mark.parametrize(
    "robots,words",
    [
        ({"lead": ["leader", "follower_9"]}, "hosts.lead.robots[1]: expected a robot of paper (leader, follower_1"),
        ({"lead": ["leader", "leader"]}, "hosts.lead.robots[1]: leader is run by host lead already"),
        ({"team": ["follower_1"]}, "hosts: no host runs follower_2, follower_3, follower_4, follower_5 of paper"),
    ],
)
def test_every_robot_of_the_scenario_on_exactly_one_host(tmp_path, robots, words):
    data = yaml.safe_load(hosts_file(tmp_path, 7).read_text())
    for name, value in robots.items():
        data["hosts"][name]["robots"] = value
    (tmp_path / "hosts.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=re.escape(words)):
        load_hosts(tmp_path / "hosts.yaml").robots(load_scenario(PAPER))


def _args(path: Path, **values) -> SimpleNamespace:
    base = {"hosts": str(path), "host": "lead", "domain_id": 64, "domain_id_given": False}
    base["domain_id_source"] = DOMAIN_FROM_DEFAULT
    return SimpleNamespace(**{**base, "layout": "per-robot", "respawn": False, **values})


def _configure(args: SimpleNamespace) -> tuple[HostsRun, Domain]:
    """:func:`configure` with the options ``args`` give, as cmas run's own options carry them."""
    return configure(args.hosts, args.host, Domain.of_args(args), args.layout, args.respawn)


#: ``args`` of a run given ``--domain-id 18``, and of one run with ``ROS_DOMAIN_ID=60`` exported
GIVEN_18 = {"domain_id": 18, "domain_id_given": True, "domain_id_source": DOMAIN_FROM_OPTION}
EXPORTED_60 = {"domain_id": 60, "domain_id_given": True, "domain_id_source": DOMAIN_FROM_ENVIRONMENT}


def test_configure_sets_the_domain_and_the_static_peers(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")  # both restored after the test
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    args = _args(hosts_file(tmp_path, 17))
    run, domain = _configure(args)
    assert run.host.name == "lead" and not run.is_main
    assert (domain.domain_id, domain.given) == (17, True)
    assert run.environment["ROS_STATIC_PEERS"] == f"{SUBNET}.1;{SUBNET}.3"
    assert run.environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST", (
        "the file's range (its default) on every host"
    )
    assert "ROS_STATIC_PEERS" not in os.environ and os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET", (
        "this process's environment is the caller's to change"
    )


@pytest.mark.parametrize(
    "domain,values,words",
    [
        (None, {}, "every host must use the same ROS domain: give domain_id: in"),
        (17, GIVEN_18, "--domain-id: 18 contradicts domain_id: 17 of .*hosts.yaml"),
        (17, {"host": "elsewhere"}, "--host: 'elsewhere' is not a host of"),
        (17, {"host": None}, "which host is this machine?"),  # none of 10.231.0.x is this machine's
        (17, {"layout": "grouped"}, "--hosts: a host's nodes run in the layout per-robot or one-process"),
        (17, {"respawn": True}, "--respawn: not with --hosts"),
    ],
)
def test_configure_refuses_what_cannot_meet(tmp_path, monkeypatch, domain, values, words):
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    with pytest.raises(UsageError, match=words):
        _configure(_args(hosts_file(tmp_path, domain), **values))
    assert "ROS_STATIC_PEERS" not in os.environ, "nothing set for a refused run"


def test_an_exported_ros_domain_id_gives_way_to_the_files_domain_id_and_says_so(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    path = hosts_file(tmp_path, 17)
    args = _args(path, **EXPORTED_60)
    _, domain = _configure(args)
    assert (domain.domain_id, domain.given, domain.source) == (17, True, str(path))
    assert capsys.readouterr().out == f"run: domain 17 from {path} (ROS_DOMAIN_ID=60 exported is ignored)\n"
    _configure(_args(path, **{**EXPORTED_60, "domain_id": 17}))
    assert capsys.readouterr().out == "", "an exported domain that is the file's is not worth a line"


def test_an_exported_ros_domain_id_is_the_domain_of_a_file_without_one(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    args = _args(hosts_file(tmp_path, None), **EXPORTED_60)
    _, domain = _configure(args)
    assert (domain.domain_id, domain.source) == (60, DOMAIN_FROM_ENVIRONMENT)


def test_ros_localhost_only_exported_with_a_hosts_file_is_refused(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "1")
    with pytest.raises(
        UsageError, match=r"--hosts: ROS_LOCALHOST_ONLY=1 \(exported\) keeps every node on this machine"
    ):
        _configure(_args(hosts_file(tmp_path, 17)))
    assert "ROS_STATIC_PEERS" not in os.environ, "nothing set for a refused run"
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "0")  # what rcl takes as off
    _configure(_args(hosts_file(tmp_path, 17)))


def test_a_host_whose_address_does_not_resolve_is_refused_naming_the_file_the_host_and_the_address(
    tmp_path, monkeypatch
):
    asked = []

    def resolver(host, *args, **kwargs):  # no query leaves this machine
        asked.append(host)
        if host == "robot-b.lan":
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        return [(socket.AF_INET, socket.SOCK_DGRAM, 0, "", ("10.231.0.9", 0))]

    monkeypatch.setattr(hosts_file_module.socket, "getaddrinfo", resolver)
    path = hosts_file(tmp_path, 17)
    data = yaml.safe_load(path.read_text())
    data["hosts"]["lead"]["address"] = "robot-a.lan"
    data["hosts"]["team"]["address"] = "robot-b.lan"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(HostsError) as caught:
        load_hosts(path)
    assert str(caught.value) == (
        f"{path}: hosts.team.address: robot-b.lan does not resolve on this machine (Name or service not known): "
        "DDS could not reach it"
    )
    assert asked == ["robot-a.lan", "robot-b.lan"], "IP addresses are not looked up"


def test_cmas_run_refuses_a_hosts_file_it_cannot_use_before_anything_starts(tmp_path):
    """The command line: an address no resolver can look up (a DNS label is at most 63
    characters: refused on this machine, no query sent), ``ROS_LOCALHOST_ONLY=1``, a ``--domain-id``
    against the file's; an exported ``ROS_DOMAIN_ID`` is not a ``--domain-id``."""
    domain = next_domain_id()
    good = hosts_file(tmp_path, domain)
    data = yaml.safe_load(good.read_text())
    for k, entry in enumerate(data["hosts"].values()):  # loopback: should a refusal fail, nothing leaves
        entry["address"] = f"127.0.0.{k + 1}"
    good.write_text(yaml.safe_dump(data))
    data["hosts"]["team"]["address"] = "a" * 70 + ".lan"
    bad = tmp_path / "unresolved.yaml"
    bad.write_text(yaml.safe_dump(data))
    other = next_domain_id()
    cases = [
        (
            ["--hosts", bad],
            {},
            f"--hosts: {bad}: hosts.team.address: {'a' * 70}.lan does not resolve on this machine (a label of the name "
            "is empty or longer than 63 characters): DDS could not reach it",
        ),
        (["--hosts", good], {"ROS_LOCALHOST_ONLY": "1"}, "--hosts: ROS_LOCALHOST_ONLY=1 (exported) keeps every node"),
        (
            ["--hosts", good, "--domain-id", other],
            {"ROS_DOMAIN_ID": str(domain)},
            f"--domain-id: {other} contradicts domain_id: {domain} of {good}",
        ),
    ]
    for extra, exported, words in cases:
        out = tmp_path / "run"
        result = subprocess.run(
            [str(CMAS), "run", "--scenario", str(PAPER), "--host", "lead", "--out", str(out), *map(str, extra)],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
            env={**os.environ, "CMAS_DOMAIN_REGISTRY": str(tmp_path / "domains"), **exported},
        )
        lines = result.stderr.splitlines()
        assert result.returncode == 1 and len(lines) == 1 and words in lines[0], (extra, exported, result.stderr)
        assert not out.exists(), "nothing made"


def test_host_without_hosts_is_a_usage_error(tmp_path):
    result = subprocess.run(
        [str(CMAS), "run", "--scenario", str(PAPER), "--host", "lead", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 1 and "--host: names a host of a hosts file: give --hosts FILE too" in result.stderr
    assert not (tmp_path / "run").exists()


# -- three network namespaces ----------------------------------------------------------------
@dataclass
class Machines:
    """The namespaces of the test: one per host (by host name), and the switch's."""

    names: dict[str, str]
    switch: str


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


@pytest.fixture
def machines():
    """Three namespaces on a bridge of their own (in a fourth), 10.231.0.1-3/24, lo up, no other
    route; deleted afterwards, whatever happened. Skips where they cannot be made."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add): not root")
    if shutil.which("ip") is None:
        pytest.skip("network namespaces need iproute2's ip command: not found")
    prefix = f"cmas-t{os.getpid()}-{time.monotonic_ns() % 100000}"
    names = {host: f"{prefix}-{ns}" for host, (ns, _) in HOSTS.items()}
    switch = f"{prefix}-sw"
    made: list[str] = []
    try:
        for ns in (switch, *names.values()):
            result = _ip("netns", "add", ns)
            if result.returncode != 0:
                pytest.skip(f"cannot make a network namespace here (ip netns add {ns}: {result.stderr.strip()})")
            made.append(ns)
        steps = [("-n", switch, "link", "add", "br0", "type", "bridge"), ("-n", switch, "link", "set", "br0", "up")]
        for k, ns in enumerate(names.values()):
            port = f"port{k}"
            steps += [
                ("link", "add", "veth0", "netns", ns, "type", "veth", "peer", "name", port, "netns", switch),
                ("-n", switch, "link", "set", port, "master", "br0", "up"),
                ("-n", ns, "addr", "add", f"{SUBNET}.{k + 1}/24", "dev", "veth0"),
                ("-n", ns, "link", "set", "veth0", "up"),
                ("-n", ns, "link", "set", "lo", "up"),
            ]
        for step in steps:
            result = _ip(*step)
            assert result.returncode == 0, f"ip {' '.join(step)}: {result.stderr}"
        yield Machines(names, switch)
    finally:
        for ns in made:
            _ip("netns", "del", ns)
        assert not {ns for ns in made if ns in _ip("netns", "list").stdout}, "every namespace of the test deleted"


def host_command(machines: Machines, host: str, hosts: Path, out: Path, *extra: str) -> list[str]:
    command = ["ip", "netns", "exec", machines.names[host], str(CMAS), "run", "--scenario", str(PAPER)]
    command += ["--hosts", str(hosts), "--speed", "0", "--duration", f"{DURATION:g}", "--one-process"]
    return command + ["--no-viz", "--progress", "off", "--out", str(out), *extra]


def run_hosts(
    machines: Machines,
    tmp_path: Path,
    hosts: Path,
    which: list[str],
    *extra: str,
    per_host: dict | None = None,
    exported: dict | None = None,
) -> dict:
    """``cmas run --hosts`` on each host of ``which`` at once (``extra`` arguments on each, then
    ``per_host[host]``), each in its namespace with a domain registry of its own (as separate
    machines have), with ``exported`` in its environment as a user's shell would have it;
    host -> (CompletedProcess, out folder)."""
    procs = {}
    try:
        for host in which:
            out = tmp_path / f"run-{host}"
            env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **(exported or {})}
            env["CMAS_DOMAIN_REGISTRY"] = str(tmp_path / f"domains-{host}")
            log = open(tmp_path / f"{host}.stdout", "w")
            procs[host] = (
                subprocess.Popen(
                    host_command(machines, host, hosts, out, *extra, *(per_host or {}).get(host, ())),
                    stdout=log,
                    stderr=subprocess.PIPE,
                    text=True,
                    env=env,
                    cwd=tmp_path,
                ),
                out,
                log,
            )
        done = {}
        for host, (proc, out, log) in procs.items():
            _, stderr = proc.communicate(timeout=240)
            log.close()
            stdout = (tmp_path / f"{host}.stdout").read_text()
            done[host] = (subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), out)
        return done
    finally:
        for proc, _, _ in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def veth_sent(machines: Machines, host: str) -> int:
    """Bytes sent so far by the veth of ``host``'s namespace."""
    link = json.loads(_ip("-n", machines.names[host], "-s", "-j", "link", "show", "veth0").stdout)[0]
    return int(link["stats64"]["tx"]["bytes"])


def exact(value):
    """A message's content, every float by its exact bits (``float.hex``), nested messages and
    arrays as lists: what bit-for-bit means, without the padding bytes between and after fields,
    which the wire and ``serialize_message`` leave undefined (the same state is 111 bytes from a
    reader in its writer's process, 112 across a network; a string's padding held stray bytes)."""
    if hasattr(value, "get_fields_and_field_types"):
        return [(name, exact(getattr(value, name))) for name in value.get_fields_and_field_types()]
    if isinstance(value, float):
        return value.hex()
    if isinstance(value, (str, bytes, bool, int)):
        return value
    return [exact(item) for item in value]  # sequences and numpy arrays


def content(bag: Path, topic: str) -> list:
    from cmas_tools.bag.reader import open_bag, read_messages

    return [exact(m.message) for m in read_messages(open_bag(bag), [topic])]


def payload_bytes(bag: Path, topics: list[str]) -> int:
    from cmas_tools.bag.reader import open_bag, read_messages

    return sum(len(m.message) for m in read_messages(open_bag(bag), topics, decode=False))


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_three_hosts_record_what_one_host_records(machines, tmp_path):
    from cmas_tools.bag.reader import open_bag, topic_counts, topic_types

    for ns in machines.names.values():  # the only route of each machine is its own /24: nothing can leave
        routes = json.loads(_ip("-n", ns, "-j", "route", "show").stdout or "[]")
        assert [r["dst"] for r in routes] == [f"{SUBNET}.0/24"], routes
    domain, exported = next_domain_id(), next_domain_id()
    hosts = hosts_file(tmp_path, domain)
    sent_before = veth_sent(machines, "team")
    # a user's default domain, exported on every host: the file's domain_id wins over it
    runs = run_hosts(machines, tmp_path, hosts, list(HOSTS), exported={"ROS_DOMAIN_ID": str(exported)})
    for host, (result, _) in runs.items():
        assert result.returncode == 0, f"{host}:\n{result.stdout}\n{result.stderr}"
        assert f"run: domain {domain} from {hosts} (ROS_DOMAIN_ID={exported} exported is ignored)" in result.stdout
    # the followers' commands and states reached the main host over the veth (not through shared
    # memory, which the namespaces share): the followers' host sent at least their bytes
    followers = [f"/follower_{k}/{t}" for k in range(1, 6) for t in ("cmd_vel", "state")]
    payload = payload_bytes(runs["base"][1] / "bag", followers)
    assert veth_sent(machines, "team") - sent_before >= payload > 0
    base, base_out = runs["base"]
    assert "run: host base (10.231.0.1, this machine): /recorder, /simulator (keeps the run)" in base.stdout
    for host in ("lead", "team"):
        assert f"run: host {host}: statistics taken by host base" in runs[host][0].stdout
        assert not (runs[host][1] / "bag").exists(), "the bag is kept by the main host alone"
    metrics = json.loads((base_out / "bag" / "metrics.json").read_text())
    assert metrics["status"] == "complete", metrics["health"]
    assert metrics["health"]["missing_stats"] == [], "every host's statistics reached the main host"
    assert metrics["recording"]["lost"] == {} and metrics["recording"]["unsent"] == {}
    assert metrics["runtime"]["hosts"]["team"] == [f"/follower_{k}/controller" for k in range(1, 6)]

    single = tmp_path / "single"
    result = subprocess.run(
        [str(CMAS), "run", "--scenario", str(PAPER), "--speed", "0", "--duration", f"{DURATION:g}", "--one-process"]
        + ["--no-viz", "--progress", "off", "--domain-id", str(next_domain_id()), "--out", str(single)],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    mine, theirs = open_bag(base_out / "bag"), open_bag(single / "bag")
    assert topic_types(mine) == topic_types(theirs)
    assert topic_counts(mine) == topic_counts(theirs)
    assert topic_counts(mine)["/leader/cmd_vel"] == round(DURATION * 50) + 1
    assert (
        metrics["recording"]["sent"] == json.loads((single / "bag" / "metrics.json").read_text())["recording"]["sent"]
    )
    same = ["/clock", "/leader/odom", "/leader/cmd_vel", "/leader/tracking_error", "/leader/state"]
    for topic in same:
        assert content(base_out / "bag", topic) == content(single / "bag", topic), f"{topic} differs"


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_a_missing_host_is_named_with_its_nodes_after_the_discovery_timeout(machines, tmp_path):
    hosts = hosts_file(tmp_path, next_domain_id())
    runs = run_hosts(machines, tmp_path, hosts, ["base", "lead"], "--startup-timeout", "8")
    base, _ = runs["base"]
    assert base.returncode == 2, base.stdout + base.stderr
    errors = [line for line in base.stderr.splitlines() if line.startswith("cmas run: error:")]
    assert (
        errors
        and "discovery incomplete after 8 s: not discovered: host team (10.231.0.3): "
        + ", ".join(f"/follower_{k}/controller" for k in range(1, 6))
        in errors[0]
    ), base.stderr
    assert "host lead" not in errors[0], "the host that came is not named"
    lead, _ = runs["lead"]
    assert lead.returncode == 2, lead.stdout + lead.stderr
    assert ENDED_EARLY in lead.stderr or NOT_FOUND in lead.stderr, lead.stderr


#: What another host says when the run ended on the main host before it started: it saw the
#: simulator come and go, or (the main host failed before this host had discovered it) never saw it.
ENDED_EARLY = "the run ended on host base before its clock started"
NOT_FOUND = "host base (10.231.0.1) not discovered within"


@pytest.mark.ros
@pytest.mark.processes
@pytest.mark.slow
def test_a_host_given_another_mission_is_refused_before_the_clock_starts(machines, tmp_path):
    """The leader's host was given another --duration: the main host names the host, the node,
    the parameter and both values (the parameters of every other host's nodes are compared)."""
    hosts = hosts_file(tmp_path, next_domain_id())
    runs = run_hosts(
        machines, tmp_path, hosts, list(HOSTS), "--startup-timeout", "20", per_host={"lead": ("--duration", "4")}
    )
    base, out = runs["base"]
    assert base.returncode == 2, base.stdout + base.stderr
    assert (
        "the hosts do not run the same mission: host lead: /leader/controller has duration = 4.0, this host 3.0"
        in base.stderr
    ), base.stderr
    assert "host team" not in base.stderr, "the followers' host runs the same mission"
    assert "run: started" not in base.stdout, "refused before the clock started"
    for host in ("lead", "team"):
        result = runs[host][0]
        assert result.returncode == 2 and (ENDED_EARLY in result.stderr or NOT_FOUND in result.stderr), result
