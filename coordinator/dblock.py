"""One writer per campaign database: the coordinator holds it while it runs, and a
command that changes a database (`cornerfarm exclude-worker`) takes it first.

An advisory `flock` on the database file itself (no file of its own to leave behind).
SQLite's own locks are POSIX record locks, which on Linux do not interact with flock,
so readers (`table --db`, the Selector) are never held up by it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from cornerfarm.common.errors import StoreError


@contextlib.contextmanager
def sole_writer(path: Path, doing: str) -> Iterator[None]:
    """Hold the database's writer lock while inside; StoreError if another process holds
    it (a coordinator running on it), saying what to do."""
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(
                f"{path} is in use: a coordinator (or another command changing it) is running "
                f"on it; stop it before {doing}"
            ) from None
        yield
    finally:
        os.close(fd)
