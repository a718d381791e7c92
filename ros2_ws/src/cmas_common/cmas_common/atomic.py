"""Atomic file output (ROS-free): a file is either absent, as it was, or complete — never half
written. Every file cmas writes (gain files, metrics, statistics, bag metadata, figures, reports)
goes through here."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_UMASK = os.umask(0)
os.umask(_UMASK)
#: what a plain open() would give; mkstemp's 0600 is for secrets, not for results
FILE_MODE = 0o666 & ~_UMASK
#: the same for a folder (``tempfile.mkdtemp`` makes 0700)
FOLDER_MODE = 0o777 & ~_UMASK


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on success it is synced and renamed
    over ``path``, on any error removed. ``mode`` is "w" (text, UTF-8) or "wb"."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_output(path) as stream:
        stream.write(text)
    return Path(path)


def write_json_atomic(path: str | Path, data) -> Path:
    """``data`` as indented JSON (keys sorted), atomically."""
    return write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def copy_file_atomic(source: str | Path, target: str | Path) -> Path:
    """``source``'s bytes as ``target``, atomically (a full disk leaves no partial copy)."""
    with open(source, "rb") as stream, atomic_output(target, "wb") as copy:
        shutil.copyfileobj(stream, copy)
    return Path(target)


class OutputError(ValueError):
    """An output path that cannot be written; the message names it and says why."""


def check_writable_file(path: str | Path, size: int = 0) -> Path:
    """``path`` (absolute), checked before any work is done that :func:`atomic_output` can write it
    later: it is not a folder, and its folder (or, when that does not exist yet, the nearest
    existing one above it) is a folder that takes a new file, on a device with ``size`` bytes
    free. Creates nothing that stays; :class:`OutputError` otherwise."""
    path = Path(path).expanduser().absolute()
    if path.is_dir():
        raise OutputError(f"{path} is a folder (give a file name)")
    existing = path.parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"cannot create {path}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: no file can be created in {existing} ({exc.strerror})") from None
    free = shutil.disk_usage(existing).free
    if free < size:
        raise OutputError(f"cannot write {path}: {free} bytes free on the device of {existing}, {size} needed")
    return path


def out_of_space(exc: BaseException) -> bool:
    """Whether ``exc`` is a full disk (ENOSPC) or an exhausted quota (EDQUOT)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)
