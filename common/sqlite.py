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
