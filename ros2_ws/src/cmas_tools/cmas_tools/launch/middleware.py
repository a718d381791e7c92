"""The user's ROS environment as a cmas command meets it: the middleware and the log folder.

Checks made before anything starts, without importing rclpy (librcl reads
``RMW_IMPLEMENTATION`` as it loads, and a middleware that is not installed ends the process at
that import: rcl's ``exiting with 102``):

- :func:`middleware_problem`: ``RMW_IMPLEMENTATION`` (or ``RCL_ASSERT_RMW_ID_MATCHES``) naming a
  middleware that is not installed, as one line that names the installed ones
  (:func:`installed_middlewares`: the ament index's ``rmw_typesupport`` resources whose library
  is there); :func:`check_middleware` raises it as a usage error. Every command that starts ROS
  nodes calls it first.
- :func:`forget_missing_middleware`: for a command that only decodes recorded messages (``cmas
  report``): the CDR bytes of a bag decode the same through any installed middleware, so a
  missing one named by the environment is dropped from this process's environment before rclpy
  is imported, instead of ending it.
- :func:`ros_log_environment`: where the ROS logs of a run's processes go. rcl writes them to
  ``$ROS_LOG_DIR``, else ``$ROS_HOME/log``, else ``~/.ros/log``; with ``HOME`` unset or not
  writable every node dies in ``rclpy.init`` (``failed to initialize logging``). Unless the user
  chose the folder, a run's go to its own run folder.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, MutableMapping
from pathlib import Path

from cmas_tools.usage import UsageError

#: The variables that name the middleware librcl loads (``RMW_IMPLEMENTATION``), or the one it
#: insists on finding (``RCL_ASSERT_RMW_ID_MATCHES``).
MIDDLEWARE_VARIABLES = ("RMW_IMPLEMENTATION", "RCL_ASSERT_RMW_ID_MATCHES")
#: The ament index resource every middleware registers, and the one entry of it that is not a
#: middleware (the loader that picks one).
RMW_RESOURCE = "rmw_typesupport"
_NOT_A_MIDDLEWARE = frozenset({"rmw_implementation"})
#: Where a run's node processes write their ROS logs, under its run folder.
ROS_LOG_FOLDER = Path("logs") / "ros"


def _prefixes(environ: Mapping[str, str]) -> list[Path]:
    return [Path(p) for p in environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _library_folders(prefix: Path, environ: Mapping[str, str]) -> list[Path]:
    extra = [Path(p) for p in environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    return [prefix / "lib", *extra]


def installed_middlewares(environ: Mapping[str, str] | None = None) -> tuple[str, ...]:
    """The ROS middlewares (``rmw_*``) installed in the prefixes of ``AMENT_PREFIX_PATH``: each
    registered in a prefix's ament index (``share/ament_index/resource_index/rmw_typesupport``)
    whose library (``lib<name>.so``) is in that prefix's ``lib`` or on ``LD_LIBRARY_PATH``.
    Sorted, without duplicates."""
    environ = os.environ if environ is None else environ
    found: set[str] = set()
    for prefix in _prefixes(environ):
        index = prefix / "share" / "ament_index" / "resource_index" / RMW_RESOURCE
        try:
            names = [entry.name for entry in index.iterdir() if entry.is_file()]
        except OSError:
            continue
        for name in names:
            if name in _NOT_A_MIDDLEWARE or name.startswith("."):
                continue
            if any((folder / f"lib{name}.so").is_file() for folder in _library_folders(prefix, environ)):
                found.add(name)
    return tuple(sorted(found))


def _missing(environ: Mapping[str, str]) -> list[tuple[str, str]]:
    """(variable, value) of each of :data:`MIDDLEWARE_VARIABLES` set to a middleware not installed."""
    named = [(name, environ.get(name, "").strip()) for name in MIDDLEWARE_VARIABLES]
    named = [(name, value) for name, value in named if value]
    if not named:
        return []
    installed = installed_middlewares(environ)
    return [(name, value) for name, value in named if value not in installed]


def middleware_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """One line if ``environ`` (default: this process's) names a ROS middleware that is not
    installed (:data:`MIDDLEWARE_VARIABLES`), naming the variable, its value and the installed
    middlewares; None if it names none or an installed one."""
    environ = os.environ if environ is None else environ
    missing = _missing(environ)
    if not missing:
        return None
    installed = installed_middlewares(environ)
    name, value = missing[0]
    here = ", ".join(installed) if installed else "none (is AMENT_PREFIX_PATH set?)"
    advice = f"unset {name}, or export one of them" if installed else f"unset {name}"
    return f"{name}={value} (exported) is not an installed ROS middleware: installed here: {here} ({advice})"


def check_middleware(environ: Mapping[str, str] | None = None) -> None:
    """:func:`middleware_problem` as a :class:`UsageError` (a command that starts ROS calls this
    before it starts anything, and before it imports rclpy)."""
    problem = middleware_problem(environ)
    if problem is not None:
        raise UsageError(problem)


def forget_missing_middleware(environ: MutableMapping[str, str] | None = None) -> list[str]:
    """Remove from ``environ`` (default: this process's) each of :data:`MIDDLEWARE_VARIABLES` that
    names a middleware not installed; returns the ``NAME=value`` removed. For a process that only
    decodes recorded messages (the same CDR through any middleware) and sends nothing; it works
    only before rclpy is first imported."""
    environ = os.environ if environ is None else environ
    removed = []
    for name, value in _missing(environ):
        del environ[name]
        removed.append(f"{name}={value}")
    return removed


def ros_log_environment(out: Path, environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables that put the ROS logs of a run whose folder is ``out`` where they can go:
    ``ROS_LOG_DIR=<out>/logs/ros`` (absolute; rcl makes the folders), unless ``environ``
    (default: this process's) says where they go (``ROS_LOG_DIR`` or ``ROS_HOME`` set): then none.
    For the environment of every node process of the run, and for the run's own process before its
    ``rclpy.init``. Makes nothing."""
    environ = os.environ if environ is None else environ
    if environ.get("ROS_LOG_DIR", "").strip() or environ.get("ROS_HOME", "").strip():
        return {}
    return {"ROS_LOG_DIR": str(Path(out).absolute() / ROS_LOG_FOLDER)}


def _nearest_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def fallback_log_environment(environ: Mapping[str, str] | None = None, temp: Path | None = None) -> dict[str, str]:
    """For a command that starts ROS in its own process without a run folder of its own (replay's
    live view): ``ROS_LOG_DIR`` under the temporary folder (``temp``, default the system's) when
    ``environ`` (default: this process's) leaves rcl only ``~/.ros/log`` and that cannot be
    written (``HOME`` unset, or not a writable folder); none otherwise, and none when the user
    chose the folder (``ROS_LOG_DIR`` or ``ROS_HOME``)."""
    environ = os.environ if environ is None else environ
    if environ.get("ROS_LOG_DIR", "").strip() or environ.get("ROS_HOME", "").strip():
        return {}
    home = environ.get("HOME", "").strip()
    if home:
        existing = _nearest_existing(Path(home) / ".ros" / "log")
        if existing.is_dir() and os.access(existing, os.W_OK | os.X_OK):
            return {}
    folder = Path(temp if temp is not None else tempfile.gettempdir()) / f"cmas-ros-log-{os.getuid()}"
    return {"ROS_LOG_DIR": str(folder)}
