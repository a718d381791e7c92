"""Finding installed data (scenarios, gain files, synthesis configs) through the ament index.

Each package installs its data under ``<prefix>/share/<package>/``; code finds it by package name,
never by a path relative to its own source file, so the same code works from the source tree
(setup links the data folders into the venv), in the venv and in a colcon install. A file field
may name such data as ``package://<package>/<path>``, the ROS convention.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PACKAGE_URL = "package://"


class ResourceError(ValueError):
    """Installed data that cannot be found; the message says which and where it was looked for."""


def share_directory(package: str) -> Path:
    """``<prefix>/share/<package>`` of an installed package: from the ament index
    (``AMENT_PREFIX_PATH``), else from this interpreter's own prefix (the venv, where the ROS
    wheels and cmas install their ament index even when the variable is unset)."""
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset or empty
        marker = Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        if marker.exists():
            return Path(sys.prefix) / "share" / package
    searched = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    places = list(dict.fromkeys([*searched, sys.prefix]))  # each prefix once, in the order searched
    unset = "" if searched else " (AMENT_PREFIX_PATH unset)"
    raise ResourceError(f"package {package!r} is not installed: not in the ament index of {', '.join(places)}{unset}")


def share_path(package: str, *parts: str) -> Path:
    """A file or folder under an installed package's share directory (it may not exist)."""
    return share_directory(package).joinpath(*parts)


def resolve_path(text: str, anchor: Path | None = None) -> Path:
    """A path as a file field gives it: ``package://pkg/rel`` is installed data; a relative path
    is taken from ``anchor`` (the folder of the file that names it), else from the working
    directory; the result is absolute."""
    if text.startswith(PACKAGE_URL):
        package, _, rest = text[len(PACKAGE_URL) :].partition("/")
        if not package or not rest:
            raise ResourceError(f"{text!r}: expected {PACKAGE_URL}<package>/<path>")
        return share_path(package, rest).resolve()
    path = Path(text).expanduser()
    if not path.is_absolute() and anchor is not None:
        path = anchor / path
    return path.resolve()
