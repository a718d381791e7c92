"""A run over several machines: ``cmas run --hosts FILE [--host NAME]``.

The hosts file (:mod:`cmas_tools.launch.hosts_file`) says which machine runs which of a run's
nodes and where each machine is. The same ``cmas run --hosts FILE ...`` is typed on every
machine (``--host NAME``, or the host whose address is this machine's). Each machine starts
only its own nodes, with ``ROS_STATIC_PEERS`` set to the other hosts' addresses (DDS discovery by
unicast to them: with ``LOCALHOST`` nothing is multicast at all) and the file's discovery range
(:func:`configure`):

- the **main** host runs the simulator, the recorder (and the viz node) exactly as a single-host
  run does, but waits first until it has discovered every node of every host
  (:func:`wait_for_nodes`: a host that is not there is named, with its missing nodes, after
  ``--startup-timeout``), then every topic's endpoints and every agent's ``~/ready`` as always, and
  starts the clock. At the end it stops its simulator and agents, asks each other host for its
  nodes' statistics (:func:`collect_statistics`: a host answers once its agents stopped), keeps
  them with its own, and stops its recorder (always a process of its own here) last, so the bag, ``metrics.json``
  (recording check, health) and the run folder are the whole run's, on this one machine;
- every **other** host (:func:`run_member`) starts its robots' agents, waits for the simulator to
  appear, supervises its processes while the simulator is there, stops them once it has left
  (the end of the mission, or of the run however the main host ended it), and serves its nodes'
  statistics on ``/cmas_run_<host>/statistics`` (std_srvs/Trigger, JSON in the message) until the
  main host has taken them. It exits 0 if the clock reached the mission's end and its nodes
  stopped cleanly, 2 otherwise (saying why), 130/143/129 if interrupted.

docs/multihost.md has the commands, the ports to open and what tests/tools/test_multihost.py proves.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from cmas_common.atomic import write_text_atomic
from cmas_common.parameters import flat_names
from cmas_tools.analysis.run_status import read_stats
from cmas_tools.launch.domains import Domain
from cmas_tools.launch.hosts_file import Host, Hosts, HostsError, load_hosts
from cmas_tools.launch.processes import (
    RECORDER,
    SIMULATOR,
    Child,
    ProcessPlan,
    RunError,
    check_alive,
    close_ros,
    death_notice,
    plan_processes,
    spawn_plan,
    stop,
    team_plan,
    teardown_timed_out,
)
from cmas_tools.scenario import Scenario
from cmas_tools.signals import interrupt_name, signals_deferred, spin_once, spin_until_future_complete
from cmas_tools.usage import (
    DOMAIN_FROM_ENVIRONMENT,
    DOMAIN_FROM_OPTION,
    EXIT_NEGATIVE,
    EXIT_OK,
    UsageError,
    interrupt_exit_code,
)

#: The layouts a host's own nodes may take (``--layout``): a process per node, or one process.
HOST_LAYOUTS = ("per-robot", "one-process")
#: How long the main host waits for the other hosts' statistics once its own agents stopped, and
#: another host for the main host to take them once its agents stopped (wall s).
COLLECT_WAIT_S = 30.0
REPORT_WAIT_S = 60.0
#: How long another host keeps answering after the main host took its statistics (a lost reply is
#: asked again) (wall s).
LINGER_S = 2.0


def _is_local(address: str) -> bool:
    """Whether ``address`` is one of this machine's (binding a UDP socket to it succeeds; nothing
    is sent). A host name is resolved first; one that does not resolve is not local."""
    try:
        infos = socket.getaddrinfo(address, None, type=socket.SOCK_DGRAM)
    except OSError:
        return False
    for family, kind, proto, _, sockaddr in infos:
        try:
            with socket.socket(family, kind, proto) as probe:
                probe.bind((sockaddr[0], 0))
            return True
        except OSError:
            continue
    return False


@dataclass
class HostsRun:
    """This machine's part of a multi-host run: the hosts file, this machine's host and the
    environment variables the run must give its nodes and its own process (``ROS_STATIC_PEERS``,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE``)."""

    hosts: Hosts
    host: Host
    environment: dict[str, str] = field(default_factory=dict)

    @property
    def is_main(self) -> bool:
        return self.host.main


def select_host(hosts: Hosts, name: str | None) -> Host:
    """The host this machine is: ``--host NAME``, or the one host whose address is this machine's."""
    if name is not None:
        return hosts.host(name)
    local = [h for h in hosts.hosts if _is_local(h.address)]
    if len(local) != 1:
        found = f"{len(local)} of them ({', '.join(h.name for h in local)})" if local else "none of them"
        raise UsageError(
            f"--hosts: which host is this machine? The addresses of {hosts.path} that are this machine's: {found}; "
            f"give --host NAME (one of {hosts.names()})"
        )
    return local[0]


def configure(path: str, name: str | None, domain: Domain, layout: str, respawn: bool) -> tuple[HostsRun, Domain]:
    """Before anything starts (before the domain is leased): read the hosts file ``path``, choose
    this machine's host (``name``: ``--host``), settle the domain, and say which
    ``ROS_STATIC_PEERS`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` every node of the run (and the
    runner's own node) must have (:attr:`HostsRun.environment`: the caller applies them; this
    process's environment is left alone).

    The domain (every host must use the same one, so none is picked at random) is the file's
    ``domain_id``, over an exported ``ROS_DOMAIN_ID`` (the user's default: one line says it is
    ignored); a ``--domain-id`` that contradicts it is refused naming both. Without one in the
    file, ``--domain-id`` or ``ROS_DOMAIN_ID``. Returns this machine's part and the run's domain:
    ``domain``, or the file's with the file's path as its source when the file gave it
    (:func:`cmas_tools.launch.domains.domain_origin`). ``ROS_LOCALHOST_ONLY=1`` exported is
    refused: rcl would ignore the static peers."""
    try:
        hosts = load_hosts(path)
    except HostsError as exc:
        raise UsageError(f"--hosts: {exc}") from None
    if os.environ.get("ROS_LOCALHOST_ONLY", "").strip() == "1":
        raise UsageError(
            f"--hosts: ROS_LOCALHOST_ONLY=1 (exported) keeps every node on this machine, and rcl then ignores "
            f"the other hosts of {hosts.path} (ROS_STATIC_PEERS): unset it (the file's discovery_range: "
            f"{hosts.discovery_range} applies)"
        )
    host = select_host(hosts, name)
    if hosts.domain_id is not None:
        if domain.source == DOMAIN_FROM_OPTION and domain.domain_id != hosts.domain_id:
            raise UsageError(
                f"--domain-id: {domain.domain_id} contradicts domain_id: {hosts.domain_id} of {hosts.path} "
                "(every host must use the same domain: leave --domain-id out, or change the file on every host)"
            )
        if domain.source == DOMAIN_FROM_ENVIRONMENT and domain.domain_id != hosts.domain_id:
            print(
                f"run: domain {hosts.domain_id} from {hosts.path} (ROS_DOMAIN_ID={domain.domain_id} exported is "
                "ignored)",
                flush=True,
            )
        domain = replace(domain, domain_id=hosts.domain_id, given=True, source=str(hosts.path))
    elif not domain.given:
        raise UsageError(
            f"--hosts: every host must use the same ROS domain: give domain_id: in {hosts.path} or --domain-id "
            "(a domain picked at random on each machine would not meet)"
        )
    if layout not in HOST_LAYOUTS:
        raise UsageError(f"--hosts: a host's nodes run in the layout {' or '.join(HOST_LAYOUTS)}, got {layout}")
    if respawn:
        raise UsageError("--respawn: not with --hosts (a dead agent on another host cannot be restarted from here)")
    environment = {
        "ROS_STATIC_PEERS": hosts.static_peers(host),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": hosts.discovery_range,
    }
    return HostsRun(hosts, host, environment), domain


def local_plans(run: HostsRun, scenario: Scenario, layout: str) -> list[ProcessPlan]:
    """The processes this host starts: its nodes (:meth:`Hosts.nodes`), a process each
    (``per-robot``, as :func:`plan_processes` names them) or all in one (``one-process``), except
    that the main host's recorder always has a process of its own: ``cmas run`` stops it last,
    after every host's agents have stopped (:func:`collect_statistics`), so the bag keeps what
    they sent last, however late it arrives (in a process shared with the simulator it would
    drain only until quiet once the simulator is done)."""
    nodes = run.hosts.nodes(scenario)[run.host.name]
    per_robot = plan_processes(scenario, "per-robot")
    if layout == "per-robot":
        return [p for p in per_robot if set(p.nodes) <= set(nodes)]
    recorder = [p for p in per_robot if p.holds_recorder and RECORDER in nodes]
    leader = scenario.leader.id if f"/{scenario.leader.id}/controller" in nodes else None
    followers = [f.id for f in scenario.followers if f"/{f.id}/controller" in nodes]
    ordered = [SIMULATOR] if SIMULATOR in nodes else []
    ordered += [f"/{leader}/controller"] if leader else []
    team = team_plan("team", [*ordered, *(f"/{f}/controller" for f in followers)], leader, followers)
    return [*recorder, team]


def describe(run: HostsRun, scenario: Scenario) -> list[str]:
    """What each host runs, a line each, for the run's first lines."""
    nodes = run.hosts.nodes(scenario)
    return [
        f"run: host {h.name} ({h.address}{', this machine' if h is run.host else ''}): "
        + ", ".join(nodes[h.name])
        + (" (keeps the run)" if h.main else "")
        for h in run.hosts.hosts
    ]


def _graph_nodes(node: Node) -> set[str]:
    return {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()}


def _simulator_present(node: Node) -> bool:
    """Whether the run's simulator is on the graph: its node, and a publisher of ``/clock`` (its
    own; a foreign one contaminates the run). In a test run the name alone stayed on another
    host's graph for minutes after a simulator stopped a few seconds after its start (the cause
    not established; rmw's node list comes from the participants' ``ros_discovery_info``
    messages, its endpoints from DDS discovery)."""
    return SIMULATOR in _graph_nodes(node) and node.count_publishers("/clock") > 0


# -- the main host -----------------------------------------------------------------------------
#: Parameters that name a file or folder of the machine a node runs on: not compared across hosts.
LOCAL_PATHS = ("stats_file", "output", "gains_file")


def _same(got, want) -> bool:
    if isinstance(want, (list, tuple)):
        return isinstance(got, (list, tuple)) and len(got) == len(want) and all(map(_same, got, want))
    if isinstance(want, bool) or isinstance(got, bool):
        return got is want
    if isinstance(want, (int, float)) and isinstance(got, (int, float)):
        return float(got) == float(want)
    return got == want


def check_parameters(node: Node, executor, run: HostsRun, scenario: Scenario, parameters: dict, timeout: float) -> None:
    """Ask every node of the other hosts for its parameters (``get_parameters``) and compare them
    with this host's ``parameters`` (the run's params file: what the same command gives there), the
    paths of :data:`LOCAL_PATHS` apart: a host given another scenario, ``--duration``, controller
    or gain set is a :class:`RunError` naming the host, node, parameter and both values, before the
    clock starts. A parameter a node does not declare is not compared."""
    differences = []
    nodes = run.hosts.nodes(scenario)
    for host in run.hosts.hosts:
        if host.main:
            continue
        for name in nodes[host.name]:
            want = {
                key: value
                for key, value in flat_names(parameters[name]["ros__parameters"]).items()
                if key.rsplit(".", 1)[-1] not in LOCAL_PATHS
            }
            client = node.create_client(GetParameters, f"{name}/get_parameters")
            try:
                future = None
                if client.wait_for_service(timeout_sec=timeout):
                    future = client.call_async(GetParameters.Request(names=list(want)))
                    spin_until_future_complete(executor, future, timeout)
                if future is None or not future.done() or future.result() is None:
                    differences.append(f"host {host.name}: {name} did not give its parameters within {timeout:g} s")
                    continue
                for key, value in zip(want, future.result().values):
                    got = parameter_value_to_python(value)
                    if got is not None and not _same(got, want[key]):
                        differences.append(f"host {host.name}: {name} has {key} = {got!r}, this host {want[key]!r}")
            finally:
                node.destroy_client(client)
    if differences:
        shown = "; ".join(differences[:6]) + (f"; and {len(differences) - 6} more" if len(differences) > 6 else "")
        raise RunError(
            f"the hosts do not run the same mission: {shown} (type the same cmas run, with the same scenario, "
            "gain file and options, on every host)"
        )


def wait_for_nodes(node: Node, executor, run: HostsRun, scenario: Scenario, children, timeout: float) -> None:
    """Spin until ``node`` has discovered every node of every host (and each other host's runner);
    past ``timeout`` s a :class:`RunError` names each host still missing nodes, its address and
    those nodes."""
    expected = run.hosts.nodes(scenario)
    runners = {h.name: f"/{h.runner}" for h in run.hosts.hosts if not h.main}
    deadline = time.monotonic() + timeout
    while True:
        check_alive(children)
        seen = _graph_nodes(node)
        missing = {
            h.name: [n for n in (*expected[h.name], *([runners[h.name]] if h.name in runners else [])) if n not in seen]
            for h in run.hosts.hosts
        }
        missing = {name: nodes for name, nodes in missing.items() if nodes}
        if not missing:
            return
        if time.monotonic() > deadline:
            said = "; ".join(
                f"host {name} ({run.hosts.host(name).address}): {', '.join(nodes)}" for name, nodes in missing.items()
            )
            raise RunError(
                f"discovery incomplete after {timeout:g} s: not discovered: {said} (is cmas run --hosts started "
                f"there, on ROS domain {node.context.get_domain_id()}, with UDP open between the hosts? "
                "docs/multihost.md)"
            )
        spin_once(executor, 0.1)


def collect_statistics(run: HostsRun, domain_id: int, stats_dir: Path, timeout: float = COLLECT_WAIT_S) -> list[str]:
    """On the main host, once its simulator and agents have stopped and before its recorder is:
    ask each other host for its nodes' statistics and write them into ``stats_dir`` (whole files;
    one of the main host's own is never replaced), so ``metrics.json`` counts the whole run. A host
    answers only once its agents have stopped, so this is also the wait that lets the recorder
    keep the last messages of every host. Returns an error line for each host that did not answer
    within ``timeout`` s or whose nodes failed (its own words)."""
    others = [h for h in run.hosts.hosts if not h.main]
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node("cmas_run_statistics", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    errors: list[str] = []
    try:
        clients = {h.name: node.create_client(Trigger, f"/{h.runner}/statistics") for h in others}
        deadline = time.monotonic() + timeout
        pending = dict(clients)
        while pending and time.monotonic() < deadline:
            for name, client in list(pending.items()):
                if not client.service_is_ready():
                    continue
                future = client.call_async(Trigger.Request())
                spin_until_future_complete(executor, future, 5.0)
                if not future.done() or future.result() is None:
                    continue
                del pending[name]
                try:
                    report = json.loads(future.result().message)
                    stats_dir.mkdir(parents=True, exist_ok=True)
                    for stem, data in report.get("stats", {}).items():
                        target = stats_dir / f"{Path(stem).name}.json"
                        if not target.exists():
                            write_text_atomic(target, json.dumps(data, indent=2))
                except (ValueError, AttributeError, OSError) as exc:  # never keeps the recorder from its stop
                    errors.append(f"host {name}: its statistics could not be kept: {exc}")
                    continue
                if report.get("error"):
                    errors.append(f"host {name}: {report['error']}")
            spin_once(executor, 0.1)
        for name in pending:
            errors.append(
                f"host {name} ({run.hosts.host(name).address}) gave no statistics of its nodes within {timeout:g} s "
                "of the end: the run's health misses them (their stats/*.json stay on that host)"
            )
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return errors


# -- another host ------------------------------------------------------------------------------
def run_member(
    run: HostsRun,
    scenario: Scenario,
    plans: list[ProcessPlan],
    duration: float,
    domain_id: int,
    params_file: Path,
    logs: Path,
    env: dict,
    startup_timeout: float,
) -> int:
    """This host's part of a run kept by another (module docstring): its exit code."""
    main = run.hosts.main
    children: list[Child] = []
    context = node = executor = None
    clock = {"t": -1.0}
    error: str | None = None  # this host's own failure (a node died), or discovery's
    ended_early: str | None = None  # the run ended on the main host before the mission's end
    interrupted: KeyboardInterrupt | None = None
    try:
        for plan in plans:
            children.append(spawn_plan(plan, params_file, logs, env))
        context = rclpy.context.Context()
        rclpy.init(context=context, domain_id=domain_id)
        node = Node(run.host.runner, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def on_clock(m) -> None:
            clock["t"] = m.clock.sec + 1e-9 * m.clock.nanosec

        node.create_subscription(Clock, "/clock", on_clock, qos_profile_sensor_data)
        deadline = time.monotonic() + startup_timeout
        while not _simulator_present(node):
            check_alive(children)
            if time.monotonic() > deadline:
                raise RunError(
                    f"host {main.name} ({main.address}) not discovered within {startup_timeout:g} s: no {SIMULATOR} "
                    f"on ROS domain {domain_id} (is cmas run --hosts started there, with UDP open between the "
                    "hosts? docs/multihost.md)"
                )
            spin_once(executor, 0.1)
        print(f"run: found {SIMULATOR} of host {main.name}: running until it ends", flush=True)
        started = time.monotonic()
        while _simulator_present(node):
            spin_once(executor, 0.25)
            for child in children:
                if child.process.poll() is not None:
                    raise RunError(death_notice(child, f"{time.monotonic() - started:.1f} s after the start"))
        end = duration - 1.0 / scenario.clock_rate - 1e-9
        if clock["t"] < end:
            seen = f"at t={clock['t']:.2f} s" if clock["t"] >= 0 else "before its clock started"
            ended_early = f"the run ended on host {main.name} {seen} (of {duration:g} s; its output says why)"
    except RunError as exc:
        error = str(exc)
    except KeyboardInterrupt as exc:
        interrupted = exc
        print(f"\nrun: interrupted by {interrupt_name(exc)}: stopping this host's nodes", file=sys.stderr)
    finally:
        with signals_deferred("run: already stopping this host's nodes"):
            stop(children, grace=max((c.stop_grace() for c in children), default=0.0))
    failed = [c for c in children if c.process.returncode not in (0, -signal.SIGINT) and not teardown_timed_out(c)]
    if failed and error is None:
        error = death_notice(failed[0], "while stopping")
    for line in (error, ended_early):
        if line is not None:
            print(f"cmas run: error: {line}", file=sys.stderr)
    try:
        if node is not None and executor is not None and interrupted is None and clock["t"] >= 0:
            _serve_statistics(node, executor, run, logs.parent / "stats", error)  # the clock ran: the main host asks
    finally:
        close_ros(executor, node, context)
    if interrupted is not None:
        return interrupt_exit_code(interrupted)
    return EXIT_NEGATIVE if error or ended_early else EXIT_OK


def _serve_statistics(node: Node, executor, run: HostsRun, stats_dir: Path, error: str | None) -> None:
    """Answer ``~/statistics`` with this host's nodes' statistics (and its error, if any) until the
    main host has asked (then :data:`LINGER_S` more) or :data:`REPORT_WAIT_S` passed."""
    report = json.dumps({"host": run.host.name, "error": error, "stats": read_stats(stats_dir)})
    asked: list[float] = []

    def statistics(request, response):
        response.success, response.message = True, report
        asked.append(time.monotonic())
        return response

    node.create_service(Trigger, "~/statistics", statistics)
    deadline = time.monotonic() + REPORT_WAIT_S
    while time.monotonic() < deadline and not (asked and time.monotonic() - asked[0] > LINGER_S):
        spin_once(executor, 0.1)
    main = run.hosts.main
    if not asked:
        print(
            f"run: warning: host {main.name} ({main.address}) did not ask for this host's statistics within "
            f"{REPORT_WAIT_S:g} s; they stay in {stats_dir}",
            file=sys.stderr,
        )
    else:
        print(f"run: host {run.host.name}: statistics taken by host {run.hosts.main.name}", flush=True)
