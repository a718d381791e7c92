"""Atomic file output (ROS-free): a file is either absent, as it was, or complete — never half
written. Every file cmas writes (gain files, metrics, statistics, bag metadata, figures, reports)
goes through here."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_UMASK = os.umask(0)
os.umask(_UMASK)
#: what a plain open() would give; mkstemp's 0600 is for secrets, not for results
FILE_MODE = 0o666 & ~_UMASK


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
