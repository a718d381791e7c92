"""ROS domains held by cmas runs on this machine, so two runs never share one.

A run holds an exclusive ``flock`` on ``<registry>/<domain>.lock`` for its whole life and writes
who it is into the file (pid, command, output folder, start time). The kernel drops the lock when
the process ends, however it ends, so a crashed run never leaves a domain taken. A run given a
domain (``--domain-id``, an exported ``$ROS_DOMAIN_ID``, a hosts file's ``domain_id``) that
another run holds refuses to start, naming that run and where the domain came from; a run given
none takes the first free domain from the default on.

The registry is ``$CMAS_DOMAIN_REGISTRY``, else ``<tmp>/cmas-domains`` (one per machine, shared by
every user: DDS domains are machine-wide).
"""

from __future__ import annotations

import fcntl
import json
import os
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO

from cmas_tools.usage import (
    DOMAIN_FROM_DEFAULT,
    DOMAIN_FROM_ENVIRONMENT,
    DOMAIN_FROM_OPTION,
    DOMAIN_ID_MAX,
    DOMAIN_ID_MIN,
    UsageError,
)


class DomainInUse(RuntimeError):
    """The domain asked for is held by another run; the message names it (``holder``: who)."""

    def __init__(self, message: str, domain_id: int | None = None, holder: str | None = None):
        super().__init__(message)
        self.domain_id, self.holder = domain_id, holder


def registry() -> Path:
    """The folder of the domain locks (created world-writable and sticky, like /tmp)."""
    folder = Path(os.environ.get("CMAS_DOMAIN_REGISTRY") or Path(tempfile.gettempdir()) / "cmas-domains")
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        try:
            folder.chmod(0o1777)
        except OSError:
            pass  # someone else's folder: locks still work if we may write into it
    return folder


@dataclass
class DomainLease:
    """A domain held by this process until :meth:`release` (or the process's end)."""

    domain_id: int
    path: Path
    stream: IO[str]

    def note(self, what: str, output: str) -> None:
        """Say who holds the domain, in its lock file (what another run's refusal quotes)."""
        if self.stream.closed or not self.stream.writable():
            return
        self.stream.seek(0)
        self.stream.truncate()
        self.stream.write(json.dumps({"pid": os.getpid(), "what": what, "output": output, "started": time.time()}))
        self.stream.flush()

    def release(self) -> None:
        if not self.stream.closed:
            self.stream.close()  # closing the descriptor drops the flock

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def holder_of(domain_id: int) -> str:
    """Who holds ``domain_id``, as its lock file says (or "another process")."""
    try:
        info = json.loads((registry() / f"{domain_id}.lock").read_text() or "{}")
    except (OSError, ValueError):
        return "another process"
    started = time.strftime("%H:%M:%S", time.localtime(info.get("started", 0)))
    return f"{info.get('what', 'a cmas run')} (pid {info.get('pid', '?')}, started {started}, output {info.get('output', '?')})"


def _try_lock(domain_id: int, what: str, output: str) -> DomainLease | None:
    path = registry() / f"{domain_id}.lock"
    try:
        stream = open(path, "a+", encoding="utf-8")  # held open for the lease's life
    except PermissionError:  # another user's lock file: a read-only descriptor locks as well
        stream = open(path, encoding="utf-8")
    try:
        fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        stream.close()
        return None
    lease = DomainLease(domain_id, path, stream)
    lease.note(what, output)
    return lease


def acquire(domain_id: int, explicit: bool, what: str, output: str) -> DomainLease:
    """Hold ``domain_id`` (``explicit``: or fail with :class:`DomainInUse` naming its holder), or,
    if not explicit, the first free domain from it upwards (wrapping round the valid range)."""
    lease = _try_lock(domain_id, what, output)
    if lease is not None:
        return lease
    if explicit:
        holder = holder_of(domain_id)
        raise DomainInUse(
            f"ROS domain {domain_id} is in use by {holder}: choose another --domain-id, "
            "or give none and a free one is taken",
            domain_id,
            holder,
        )
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    for k in range(1, span):
        candidate = DOMAIN_ID_MIN + (domain_id - DOMAIN_ID_MIN + k) % span
        if candidate == 0:
            continue  # the ROS default domain: anything unconfigured on this machine talks there
        lease = _try_lock(candidate, what, output)
        if lease is not None:
            return lease
    raise DomainInUse(f"every ROS domain {DOMAIN_ID_MIN + 1}..{DOMAIN_ID_MAX} is held by a cmas run")


#: Set by a command that holds a lease for the runs it starts (``cmas compare``): those runs use
#: that domain without leasing it again.
INHERITED = "CMAS_DOMAIN_LEASE"


def acquire_for(domain_id: int, explicit: bool, what: str, output: str) -> DomainLease | None:
    """:func:`acquire`, unless the process that started this one holds ``domain_id`` for it
    (``$CMAS_DOMAIN_LEASE``): then None, and nothing to release."""
    if os.environ.get(INHERITED, "") == str(domain_id):
        return None
    return acquire(domain_id, explicit, what, output)


@dataclass(frozen=True)
class Domain:
    """A command's ROS domain and where it came from: ``source`` is :data:`DOMAIN_FROM_OPTION`,
    :data:`DOMAIN_FROM_ENVIRONMENT`, :data:`DOMAIN_FROM_DEFAULT` (:mod:`cmas_tools.usage`) or the
    path of the file that gave it (a hosts file's ``domain_id``); ``given`` whether the user chose
    it (then it is not moved to a free one)."""

    domain_id: int
    given: bool
    source: str

    @classmethod
    def of_args(cls, args) -> Domain:
        """The domain of a command's parsed ``--domain-id`` (``args.domain_id``,
        ``args.domain_id_given``, ``args.domain_id_source``)."""
        given = bool(getattr(args, "domain_id_given", False))
        source = getattr(args, "domain_id_source", None)
        if source is None:
            source = DOMAIN_FROM_OPTION if given else DOMAIN_FROM_DEFAULT
        return cls(args.domain_id, given, source)


def domain_origin(domain) -> str:
    """Where a command's domain (a :class:`Domain`, or parsed arguments: :meth:`Domain.of_args`)
    came from, as its messages name it: ``--domain-id 60``, ``ROS_DOMAIN_ID=60 (exported)``, ``the
    default domain 64``, or ``domain_id: 14 of <file>`` (a source that is a file's path: a hosts
    file's, :func:`cmas_tools.launch.hosts.configure`)."""
    if not isinstance(domain, Domain):
        domain = Domain.of_args(domain)
    if domain.source == DOMAIN_FROM_OPTION:
        return f"--domain-id {domain.domain_id}"
    if domain.source == DOMAIN_FROM_ENVIRONMENT:
        return f"ROS_DOMAIN_ID={domain.domain_id} (exported)"
    if domain.source == DOMAIN_FROM_DEFAULT:
        return f"the default domain {domain.domain_id}"
    return f"domain_id: {domain.domain_id} of {domain.source}"


def lease_domain(domain: Domain, what: str, output: str) -> tuple[DomainLease | None, Domain]:
    """:func:`acquire_for` for ``domain``: the lease (None if the parent holds it) and the domain
    taken (a default one in use moves on to the next free one). A domain in use is a usage error
    naming its holder and where the domain came from (:func:`domain_origin`: the option, the
    exported ``ROS_DOMAIN_ID``, a hosts file)."""
    try:
        lease = acquire_for(domain.domain_id, domain.given, what, output)
    except DomainInUse as exc:
        origin = domain_origin(domain)
        if domain.source == DOMAIN_FROM_ENVIRONMENT:
            raise UsageError(
                f"{origin}: ROS domain {domain.domain_id} is in use by {exc.holder}: give --domain-id N, "
                "or unset ROS_DOMAIN_ID and a free one is taken"
            ) from None
        if domain.source not in (DOMAIN_FROM_OPTION, DOMAIN_FROM_DEFAULT):  # a file's domain_id
            raise UsageError(
                f"{origin}: ROS domain {domain.domain_id} is in use by {exc.holder}: stop that run, or "
                f"change domain_id in {domain.source} on every host"
            ) from None
        raise UsageError(f"--domain-id: {exc}") from None
    if lease is not None:
        domain = replace(domain, domain_id=lease.domain_id)
    return lease, domain


def lease_for_args(args, what: str, output: str) -> DomainLease | None:
    """:func:`lease_domain` for a command's parsed ``--domain-id`` (:meth:`Domain.of_args`); the
    domain taken is written back to ``args.domain_id``."""
    lease, domain = lease_domain(Domain.of_args(args), what, output)
    args.domain_id = domain.domain_id
    return lease
