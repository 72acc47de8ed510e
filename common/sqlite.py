"""One explicit SQLite transaction on a connection in autocommit mode.

The coordinator's store and the worker's spool open their connections with
`isolation_level=None`, so that nothing begins or commits behind their back; a batch
of writes is then one transaction only when it is asked for.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def transaction(conn: sqlite3.Connection, immediate: bool = False) -> Iterator[None]:
    """Everything inside commits together, or nothing does (rollback, then re-raise).

    `immediate` takes the write lock at the start (BEGIN IMMEDIATE), so a transaction
    that will write never fails half-way for want of it.
    """
    conn.execute("BEGIN IMMEDIATE" if immediate else "BEGIN")
    try:
        yield
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


@contextmanager
def savepoint(conn: sqlite3.Connection, name: str = "event") -> Iterator[None]:
    """A nested transaction inside the current one: an exception inside undoes only what
    was written inside (ROLLBACK TO), then re-raises; the outer transaction goes on."""
    conn.execute(f"SAVEPOINT {name}")
    try:
        yield
    except BaseException:
        conn.execute(f"ROLLBACK TO {name}")
        conn.execute(f"RELEASE {name}")
        raise
    conn.execute(f"RELEASE {name}")
