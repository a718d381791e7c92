"""The hosts file of a multi-host run (``cmas run --hosts FILE``): which machine runs which of a
run's nodes and where each machine is::

    domain_id: 42                # optional: else --domain-id, the same on every host
    discovery_range: LOCALHOST   # ROS_AUTOMATIC_DISCOVERY_RANGE on every host (LOCALHOST or SUBNET)
    main: base                   # the host of the simulator and the recorder: it keeps the run
    hosts:
      base: {address: 192.168.1.10}
      robot-a: {address: 192.168.1.11, robots: [leader]}
      robot-b: {address: 192.168.1.12, robots: others}   # every robot no other host names

:func:`load_hosts` reads and validates it; :mod:`cmas_tools.launch.hosts` runs this machine's part.
"""

from __future__ import annotations

import ipaddress
import re
import socket
from dataclasses import dataclass
from pathlib import Path

from cmas_common.fields import Fields, read_yaml
from cmas_tools.launch.processes import RECORDER, SIMULATOR
from cmas_tools.scenario import Scenario, ScenarioError
from cmas_tools.usage import DOMAIN_ID_MAX, DOMAIN_ID_MIN, UsageError

#: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` values a hosts file may ask for: ``LOCALHOST`` (multicast
#: nowhere; the hosts find each other through ``ROS_STATIC_PEERS`` only) or ``SUBNET`` (also
#: multicast on the local subnet). ``OFF`` would ignore the static peers; ``SYSTEM_DEFAULT`` is
#: the same as ``SUBNET`` in Jazzy.
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET")
#: ``robots: others``: every robot of the scenario that no other host names.
OTHERS = "others"

_HOST_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]*\Z")
_HOST_ADDRESS = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?\Z")  # a DNS name


class HostsError(ValueError):
    """A bad hosts file, named by file and field."""


@dataclass(frozen=True)
class Host:
    """One machine of a run: its name, address, and the robots it runs (None: ``others``)."""

    name: str
    address: str
    robots: tuple[str, ...] | None
    main: bool

    @property
    def runner(self) -> str:
        """The name of this host's ``cmas run`` node on the graph: ``cmas_run`` on the main host (as
        in a single-host run), ``cmas_run_<host>`` on another."""
        return "cmas_run" if self.main else "cmas_run_" + re.sub(r"[^A-Za-z0-9_]", "_", self.name)


@dataclass(frozen=True)
class Hosts:
    """A hosts file, validated (:func:`load_hosts`)."""

    path: Path
    hosts: tuple[Host, ...]
    discovery_range: str
    domain_id: int | None

    @property
    def main(self) -> Host:
        return next(h for h in self.hosts if h.main)

    def host(self, name: str) -> Host:
        for host in self.hosts:
            if host.name == name:
                return host
        raise UsageError(f"--host: {name!r} is not a host of {self.path}; expected one of {self.names()}")

    def names(self) -> str:
        return ", ".join(h.name for h in self.hosts)

    def static_peers(self, host: Host) -> str:
        """``ROS_STATIC_PEERS`` on ``host``: every other host's address, ``;``-separated."""
        return ";".join(h.address for h in self.hosts if h is not host)

    def robots(self, scenario: Scenario) -> dict[str, tuple[str, ...]]:
        """The robots each host runs, by host name, every robot of ``scenario`` on exactly one
        host; a robot the scenario lacks, one named twice, or one no host runs is a
        :class:`ScenarioError` naming the file and field."""
        ids = scenario.robot_ids
        where: dict[str, str] = {}
        for host in self.hosts:
            for k, robot in enumerate(host.robots or ()):
                field = f"{self.path}: hosts.{host.name}.robots[{k}]"
                if robot not in ids:
                    raise ScenarioError(
                        f"{field}: expected a robot of {scenario.name} ({', '.join(ids)}), got {robot!r}"
                    )
                if robot in where:
                    raise ScenarioError(f"{field}: {robot} is run by host {where[robot]} already (one host per robot)")
                where[robot] = host.name
        rest = tuple(r for r in ids if r not in where)
        others = [h for h in self.hosts if h.robots is None]
        if rest and not others:
            raise ScenarioError(
                f"{self.path}: hosts: no host runs {', '.join(rest)} of {scenario.name} "
                f"(name them in a host's robots, or give one host robots: {OTHERS})"
            )
        return {h.name: (rest if h.robots is None else h.robots) for h in self.hosts}

    def nodes(self, scenario: Scenario) -> dict[str, tuple[str, ...]]:
        """The fully qualified names of the nodes each host runs (the viz node apart)."""
        robots = self.robots(scenario)
        return {
            h.name: ((RECORDER, SIMULATOR) if h.main else ()) + tuple(f"/{r}/controller" for r in robots[h.name])
            for h in self.hosts
        }


def load_hosts(path: str | Path) -> Hosts:
    """Read and validate a hosts file (format above); errors are :class:`HostsError` naming the
    file and field. Robots are checked against a scenario later (:meth:`Hosts.robots`)."""
    path = Path(path)
    top = Fields(
        str(path),
        "",
        read_yaml(path, HostsError),
        allowed=("domain_id", "discovery_range", "main", "hosts"),
        required=("main", "hosts"),
        error=HostsError,
    )
    domain = (
        top.integer("domain_id", None, minimum=DOMAIN_ID_MIN, maximum=DOMAIN_ID_MAX) if "domain_id" in top else None
    )
    discovery = top.text("discovery_range", "LOCALHOST", choices=DISCOVERY_RANGES)
    table = top.mapping("hosts")
    if len(table.data) < 2:
        table.fail(
            "", f"expected at least two hosts (one is a single-host run: leave --hosts out), got {len(table.data)}"
        )
    main = top.text("main")
    if main not in table.data:
        top.fail("main", f"expected one of the hosts ({', '.join(map(str, table.data))}), got {main!r}")
    hosts: list[Host] = []
    addresses: dict[str, str] = {}
    for name in table.data:
        if not isinstance(name, str) or not _HOST_NAME.match(name):
            table.fail(name, "expected a host name (a letter, then letters, digits, '_', '-', '.')")
        entry = table.mapping(name, allowed=("address", "robots"), required=("address",))
        address = entry.text("address")
        if not _is_address(address):
            entry.fail("address", f"expected an IP address or a host name, got {address!r}")
        unresolved = _resolution_problem(address)
        if unresolved is not None:
            entry.fail("address", f"{address} does not resolve on this machine ({unresolved}): DDS could not reach it")
        if address in addresses:
            entry.fail("address", f"{address} is host {addresses[address]}'s already (one host per machine)")
        addresses[address] = name
        robots: tuple[str, ...] | None
        if entry.get("robots", ()) == OTHERS:
            robots = None
        else:
            robots = tuple(entry.strings("robots", []))
        if robots == () and name != main:
            entry.fail("robots", f"expected the robots this host runs (a list, or {OTHERS}): it runs nothing")
        hosts.append(Host(name, address, robots, name == main))
    if sum(h.robots is None for h in hosts) > 1:
        first, second = [h.name for h in hosts if h.robots is None][:2]
        table.fail(f"{second}.robots", f"robots: {OTHERS} on one host only (host {first} has it)")
    return Hosts(path, tuple(hosts), discovery, domain)


def _is_address(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(_HOST_ADDRESS.match(text))


def _resolution_problem(address: str) -> str | None:
    """None if ``address`` is an IP address or a host name this machine resolves (as Fast DDS
    resolves ``ROS_STATIC_PEERS``), else the resolver's reason."""
    try:
        ipaddress.ip_address(address)
        return None
    except ValueError:
        pass
    try:
        socket.getaddrinfo(address, None, type=socket.SOCK_DGRAM)
    except UnicodeError:  # refused before any query: no DNS name has such a label
        return "a label of the name is empty or longer than 63 characters"
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
