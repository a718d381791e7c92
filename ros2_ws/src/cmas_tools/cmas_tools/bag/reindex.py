"""Turn the bag folder of a killed recorder back into a complete bag (``cmas bag reindex``).

A recorder killed with SIGKILL leaves ``<name>.mcap`` without its summary, footer and ``rosbag2``
metadata record, and no ``metadata.yaml``. :func:`reindex_bag` reads every complete record of it
(:func:`cmas_tools.bag.reader.open_bag` with ``allow_truncated``: every complete chunk, and the
complete messages of an uncompressed chunk the file cuts short), and writes a complete copy with
:class:`cmas_tools.bag.writer.BagWriter`: the same topics, types, schema texts, QoS and type
hashes, every message with its times and sequence number, then the summary (statistics, chunk
and message indexes), the ``rosbag2`` record and ``metadata.yaml``.

No step can lose data, whatever stops it:

1. the copy is written and checked (read back whole: every topic's count) in the work folder
   ``<bag>/.cmas-reindex``, which nothing else reads and a later run discards;
2. the original stays in the folder as ``<name>.mcap.orig`` (a hard link, or a synced copy where
   links are refused), and the copy replaces ``<name>.mcap`` by one rename; at no instant is
   there no ``<name>.mcap``;
3. ``metadata.yaml`` comes last, by rename (one already there is kept as ``metadata.yaml.orig``).

Run again after an interruption, it finishes the job: a ``.orig`` that is the same file as the
truncated ``.mcap`` is step 2 cut short; a complete ``.mcap`` without ``metadata.yaml`` gets one.
A ``metadata.yaml`` that is empty or invalid (not YAML, not a bag's, naming a file that is not
there) is rebuilt like a missing one, the old one kept as ``metadata.yaml.orig``. A complete bag
(summary and a ``metadata.yaml`` that agrees with it) is left as it is. A damaged
one (a chunk that fails its CRC: bytes changed after they were written) is refused, unchanged:
dropping its damaged chunks would make a bag that reads as whole what is not.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from cmas_common.atomic import write_text_atomic
from cmas_tools.bag.reader import (
    METADATA_FILE,
    Bag,
    BagError,
    Truncation,
    open_bag,
    raw_records,
    read_metadata_yaml,
    topic_counts,
)
from cmas_tools.bag.writer import BagWriter, TopicEntry, bag_metadata, metadata_yaml

WORK_FOLDER = ".cmas-reindex"
ORIGINAL_SUFFIX = ".orig"


class ReindexError(Exception):
    """The bag folder cannot be reindexed as it is; the message says why and what was left as it was."""


@dataclass(frozen=True)
class ReindexResult:
    """What :func:`reindex_bag` did: ``action`` is ``complete`` (nothing changed), ``metadata``
    (only ``metadata.yaml`` written) or ``reindexed`` (a new complete ``.mcap`` too)."""

    folder: Path
    mcap_path: Path
    action: str
    counts: dict[str, int]  # messages per topic in the bag now
    original: Path | None = None  # the kept original .mcap (reindexed)
    truncation: Truncation | None = None  # what could be read of the original (reindexed, truncated)


def reindex_bag(folder: Path | str) -> ReindexResult:
    """Make ``folder`` a complete bag folder; :class:`ReindexError` or :class:`BagError` if it is no
    bag folder or cannot be made one (nothing is changed then)."""
    folder = Path(folder)
    if not folder.exists():
        raise ReindexError(f"no bag at {folder}: the path does not exist")
    if not folder.is_dir():
        raise ReindexError(f"{folder} is a file: give the bag folder (the folder holding the .mcap and metadata.yaml)")
    work = folder / WORK_FOLDER
    if work.is_dir():
        shutil.rmtree(work)  # an earlier reindex stopped before it finished: its half-made copy
    bag = _open_folder(folder)
    if bag.truncation is not None and bag.truncation.damaged:
        raise ReindexError(
            f"{bag.path} is damaged ({', '.join(bag.truncation.damaged)}): its bytes changed after they were "
            "written; reindexing rebuilds what a killed recorder left, it does not repair changed bytes "
            "(nothing was changed)"
        )
    if not bag.indexed:
        return _rewrite(folder, bag, work)
    try:
        listed = read_metadata_yaml(folder)
    except BagError:
        listed = None  # unreadable: replaced below, and kept as metadata.yaml.orig
    if _agrees(bag, listed):
        return ReindexResult(folder, bag.path, "complete", topic_counts(bag))
    _keep_original(folder / METADATA_FILE)
    write_text_atomic(folder / METADATA_FILE, metadata_yaml(_summary_metadata(bag)))
    _sync_folder(folder)
    return ReindexResult(folder, bag.path, "metadata", topic_counts(bag))


def _open_folder(folder: Path) -> Bag:
    """The bag of ``folder``, truncated or not. A ``metadata.yaml`` that cannot be used (empty, not
    YAML, not a bag's, or naming a file that is not there) is not what finds the ``.mcap`` then:
    the folder's one ``.mcap`` file is read, and the metadata is rebuilt from it."""
    try:
        listed = read_metadata_yaml(folder)
        files = listed.get("relative_file_paths") if listed else None
        usable = listed is None or (
            isinstance(files, list) and files and all(isinstance(f, str) and (folder / f).is_file() for f in files)
        )
    except BagError:
        usable = False
    if usable:
        return open_bag(folder, allow_truncated=True)
    found = sorted(p for p in folder.glob("*.mcap") if p.is_file())
    if not found:
        raise BagError(f"bag folder {folder} has no .mcap file")
    if len(found) > 1:
        raise ReindexError(
            f"bag folder {folder} holds {len(found)} .mcap files ({', '.join(p.name for p in found)}) and its "
            f"{METADATA_FILE} cannot say which is the bag: move the others out first (nothing was changed)"
        )
    bag = open_bag(found[0], allow_truncated=True)
    bag.folder = folder
    return bag


def _rewrite(folder: Path, bag: Bag, work: Path) -> ReindexResult:
    original = bag.path.with_name(bag.path.name + ORIGINAL_SUFFIX)
    if original.exists() and not os.path.samefile(original, bag.path):
        raise ReindexError(
            f"{original} already exists and is not {bag.path.name}: move it out of the bag folder first "
            "(nothing was changed)"
        )
    missing_type = [name for name, info in bag.topics.items() if not info.type_name]
    if missing_type:
        raise ReindexError(f"{bag.path}: the type of {', '.join(missing_type)} was lost with its schema record")
    custom = {"reindexed_from": original.name}
    if bag.truncation is not None:
        custom["recovered"] = bag.truncation.describe()
    work.mkdir()
    try:
        with BagWriter(work, file_name=bag.path.name, flush_interval_s=math.inf, custom_data=custom) as writer:
            for name, info in bag.topics.items():
                writer.add_topic(
                    name, info.type_name, info.offered_qos_profiles, info.type_hash, info.schema_data or None
                )
            for record in raw_records(bag):
                writer.write(
                    record.topic, record.data, record.log_time_ns, record.publish_time_ns, sequence=record.sequence
                )
        copy = open_bag(work)  # strict: the copy must be whole
        if topic_counts(copy) != topic_counts(bag):
            raise ReindexError(
                f"{bag.path}: the rewritten copy holds {topic_counts(copy)}, not the {topic_counts(bag)} read "
                "(nothing was changed)"
            )
        if not original.exists():
            _link_or_copy(bag.path, original)
        os.replace(work / bag.path.name, bag.path)
        _keep_original(folder / METADATA_FILE)
        os.replace(work / METADATA_FILE, folder / METADATA_FILE)
        _sync_folder(folder)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return ReindexResult(folder, bag.path, "reindexed", topic_counts(copy), original, bag.truncation)


def _agrees(bag: Bag, listed: dict | None) -> bool:
    """Whether ``metadata.yaml``'s bag metadata names this file and its counts per topic."""
    if not isinstance(listed, dict):
        return False
    try:
        files = list(listed.get("relative_file_paths") or [])
        counts = {
            entry["topic_metadata"]["name"]: int(entry["message_count"])
            for entry in listed.get("topics_with_message_count") or []
        }
        total = int(listed.get("message_count", -1))
    except (KeyError, TypeError, ValueError):
        return False
    return files == [bag.path.name] and counts == topic_counts(bag) and total == bag.message_count


def _summary_metadata(bag: Bag) -> dict:
    """The bag metadata of a finished file: its ``rosbag2`` record if it has one, else rebuilt from its summary."""
    if isinstance(bag.metadata, dict) and bag.metadata.get("relative_file_paths") == [bag.path.name]:
        return bag.metadata
    topics = [
        TopicEntry(name, info.type_name, info.offered_qos_profiles, info.type_hash, info.message_count)
        for name, info in bag.topics.items()
    ]
    first = bag.start_ns if bag.message_count else None
    last = bag.end_ns if bag.message_count else None
    return bag_metadata(bag.path.name, topics, first, last, os.environ.get("ROS_DISTRO") or "jazzy")


def _link_or_copy(source: Path, target: Path) -> None:
    """``target`` becomes a second name of ``source`` (a hard link), or a synced copy of it."""
    try:
        os.link(source, target)
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links
        partial = target.with_name(target.name + ".partial")
        shutil.copyfile(source, partial)
        with open(partial, "rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(partial, target)


def _keep_original(path: Path) -> None:
    """Keep an existing ``path`` as ``<path>.orig`` (unless one is kept already) before it is replaced."""
    kept = path.with_name(path.name + ORIGINAL_SUFFIX)
    if path.is_file() and not kept.exists():
        _link_or_copy(path, kept)


def _sync_folder(folder: Path) -> None:
    """Make the renames in ``folder`` durable."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
