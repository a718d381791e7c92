"""Message definitions the way rosbag2 stores them in MCAP schemas (no rclpy).

``full_definition("nav_msgs/msg/Odometry")`` is the ``ros2msg`` schema text that rosbag2 (Jazzy,
``rosbag2_cpp::LocalMessageDefinitionSource``) writes: the type's own ``.msg`` file verbatim,
then every dependency, depth-first (pre-order), each at most once, each preceded by a newline, a
line of 80 ``=`` and ``MSG: pkg/Type``. Dependencies of one definition are visited in sorted
order of their names, as rosbag2's ``std::set`` does, and are named as ``pkg/Type`` (a field
type without a package gets the package of the file it appears in), as in rosbag2's own test
``can_find_msg_deps``. Readers (mcap_ros2, rosbags, Foxglove) accept this form.

The ``.msg`` files are found through the ament index (:mod:`cmas_common.resources`), in
``<prefix>/share/<pkg>/msg/<Type>.msg``.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

from cmas_common.resources import ResourceError, share_directory

SEPARATOR = "=" * 80

#: Field types that are not messages (``string<=N`` and ``wstring`` bounds are stripped first).
PRIMITIVE_TYPES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)

_TYPE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")


class DefinitionNotFound(LookupError):
    """A message type's ``.msg`` file (or its package) is not installed where the index says."""


def split_type_name(type_name: str) -> tuple[str, str]:
    """``"pkg/msg/Type"`` or ``"pkg/Type"`` -> ``("pkg", "Type")``; ValueError for anything else."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(f"not a ROS message type name: {type_name!r} (expected 'pkg/msg/Type')")
    return match.group(1), match.group(3)


def _package_share(package: str) -> Path:
    try:
        return share_directory(package)
    except ResourceError as exc:
        raise DefinitionNotFound(
            f"message package {exc}; set AMENT_PREFIX_PATH to the prefix that installs it"
        ) from None


@functools.cache
def msg_text(type_name: str) -> str:
    """The verbatim text of one type's ``.msg`` file."""
    package, name = split_type_name(type_name)
    path = _package_share(package) / "msg" / f"{name}.msg"
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DefinitionNotFound(
            f"no message definition {path} for '{type_name}' (package '{package}' is installed but has no "
            f"msg/{name}.msg; check the type name and AMENT_PREFIX_PATH)"
        ) from None


def field_dependencies(text: str, package: str) -> list[str]:
    """The message types a ``.msg`` text's fields use, as sorted, unique ``pkg/Type`` names."""
    dependencies = set()
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        field_type = re.sub(r"\[[^\]]*\]$", "", tokens[0])  # arrays: Type[], Type[3], Type[<=3]
        field_type = re.sub(r"<=\d+$", "", field_type)  # bounded strings: string<=10
        if field_type in PRIMITIVE_TYPES:
            continue
        if "/" in field_type:
            dep_package, dep_name = split_type_name(field_type)
        else:
            dep_package, dep_name = package, field_type
        dependencies.add(f"{dep_package}/{dep_name}")
    return sorted(dependencies)


@functools.cache
def full_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text rosbag2 writes for ``type_name`` (``"pkg/msg/Type"``)."""
    seen: set[str] = set()

    def expand(name: str) -> str:
        package, _ = split_type_name(name)
        text = msg_text(name)
        parts = [text]
        for dependency in field_dependencies(text, package):
            if dependency in seen:
                continue
            seen.add(dependency)
            parts.append(f"\n{SEPARATOR}\nMSG: {dependency}\n")
            parts.append(expand(dependency))
        return "".join(parts)

    return expand(type_name)


@functools.cache
def type_hash(type_name: str) -> str:
    """The type's ``RIHS01_...`` hash from the ``.json`` type description rosidl installs."""
    package, name = split_type_name(type_name)
    path = _package_share(package) / "msg" / f"{name}.json"
    wanted = f"{package}/msg/{name}"
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
    except FileNotFoundError:
        raise DefinitionNotFound(f"no type description {path} for '{type_name}'") from None
    except (KeyError, ValueError) as exc:
        raise DefinitionNotFound(f"type description {path} has no readable 'type_hashes': {exc}") from None
    for entry in hashes:
        if entry.get("type_name") == wanted:
            return entry["hash_string"]
    raise DefinitionNotFound(f"type description {path} lists no hash for '{wanted}'")
