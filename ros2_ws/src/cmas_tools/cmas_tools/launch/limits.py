"""The user's process limit against a run's processes, checked before any is started (ROS-free).

``RLIMIT_NPROC`` (``ulimit -u``) caps the tasks a user's real uid has, and the kernel counts
every thread as a task: a fork past it fails with ``EAGAIN`` (Python's ``BlockingIOError``), in
the middle of a start. A node process here has :data:`THREADS_PER_NODE_PROCESS` threads (rclpy's
Python thread and Fast DDS's own), so the per-robot layout of N robots needs about 17 (N + 3)
tasks beside those the user already runs. :func:`check_process_limit` says before the first
spawn whether they fit, and how to make them fit if not. A task of root or of a process with
``CAP_SYS_RESOURCE`` or ``CAP_SYS_ADMIN`` is not limited (the kernel does not check them).
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

__all__ = ["THREADS_PER_NODE_PROCESS", "ProcessLimitError", "check_process_limit", "exempt", "user_tasks"]

#: Threads of one node process, measured in ``/proc/<pid>/status`` during a per-robot run of the
#: paper scenario (rclpy 7, Fast DDS, EventsExecutor): 16 for a follower, the simulator and the
#: recorder, 17 for the leader (the team process of ``one-process`` holds the same DDS threads).
THREADS_PER_NODE_PROCESS = 17

#: Capability bits (linux/capability.h) that exempt a task from RLIMIT_NPROC.
_CAP_SYS_ADMIN = 21
_CAP_SYS_RESOURCE = 24


class ProcessLimitError(ValueError):
    """A run whose processes do not fit under the user's process limit; the message says how many
    tasks it needs, the limit, and what to do."""


def user_tasks(uid: int | None = None, proc: Path = Path("/proc")) -> int:
    """The tasks (threads) of the processes whose real uid is ``uid`` (default: ours), as
    ``/proc/<pid>/status`` lists them; processes that end while being read are left out."""
    uid = os.getuid() if uid is None else uid
    total = 0
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        try:
            real_uid = int(fields["Uid"].split()[0])
            threads = int(fields["Threads"])
        except (KeyError, ValueError, IndexError):
            continue
        if real_uid == uid:
            total += threads
    return total


def exempt(status: Path = Path("/proc/self/status"), uid: int | None = None) -> bool:
    """Whether this process's children escape RLIMIT_NPROC: its real ``uid`` (default: ours) is
    root's, or ``status`` lists ``CAP_SYS_RESOURCE`` or ``CAP_SYS_ADMIN`` in its effective set."""
    if (os.getuid() if uid is None else uid) == 0:
        return True
    try:
        line = next(line for line in status.read_text().splitlines() if line.startswith("CapEff:"))
    except (OSError, StopIteration):
        return False
    caps = int(line.split()[1], 16)
    return bool(caps & (1 << _CAP_SYS_RESOURCE) or caps & (1 << _CAP_SYS_ADMIN))


def check_process_limit(
    processes: int,
    layout: str = "per-robot",
    *,
    limit: int | None = None,
    running: int | None = None,
    threads_per_process: int = THREADS_PER_NODE_PROCESS,
    is_exempt: bool | None = None,
) -> None:
    """Raise :class:`ProcessLimitError` unless ``processes`` more node processes (of
    ``threads_per_process`` threads each) fit beside the ``running`` tasks of the user under
    ``limit``. Defaults: the soft ``RLIMIT_NPROC``, :func:`user_tasks`, :func:`exempt`; an
    unlimited or exempt user always fits. ``layout`` names the layout asked for in the message
    (``--layout one-process`` and ``--processes K`` need fewer processes)."""
    if processes <= 0:
        return
    if is_exempt is None:
        is_exempt = exempt()
    if limit is None:
        limit = resource.getrlimit(resource.RLIMIT_NPROC)[0]
    if is_exempt or limit == resource.RLIM_INFINITY or limit < 0:
        return
    if running is None:
        running = user_tasks()
    needed = processes * threads_per_process
    if running + needed <= limit:
        return
    room = max(0, (limit - running) // threads_per_process)
    fewer = f" or --processes K with K < {room} (K agent processes and the viewer)" if room > 2 else ""
    raise ProcessLimitError(
        f"the {layout} layout needs {processes} node processes of about {threads_per_process} threads "
        f"each ({needed} tasks), and with the {running} tasks this user already runs that passes the "
        f"process limit of {limit} (ulimit -u; RLIMIT_NPROC counts threads), room for {room}: "
        f"use --layout one-process{fewer}, or raise the limit"
    )
