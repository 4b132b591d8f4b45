"""Safe writes: atomic file replacement, strict JSON, and an exclusive lock on a directory a process
writes into. A reader sees the old file or the whole new one, never a partial one; two writers never
share a directory."""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

LOCK_NAME = ".lock"


class LockedError(OSError):
    """The directory is locked by another live process; the message names it and the holder's pid."""


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Write to a temporary file beside `path`, fsync it, then rename it over `path`.

    On any error the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes owner-only files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def finite_or_none(value: Any) -> Any:
    """`value` with every NaN or infinite float (in dicts, lists, tuples) replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    return value


def strict_json(value: Any, **kwargs) -> str:
    """JSON that every parser reads: undefined numbers (NaN, infinity) become null, never `NaN`."""
    return json.dumps(finite_or_none(value), allow_nan=False, **kwargs)


@contextlib.contextmanager
def exclusive_lock(directory: str | os.PathLike) -> Iterator[None]:
    """Hold an OS file lock (flock) on `directory` while the block runs; a second holder gets LockedError.

    The kernel releases the lock when the process exits, however it ends (kill -9 included), so a
    crash never leaves a stale lock. The lock file stays: removing it would let a waiting process lock
    a file that a third one can no longer see."""
    path = Path(directory) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise LockedError(f"{directory}: in use by another process (pid {holder}); wait until it ends, or "
                          "use another directory") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
