"""The worker's local spool: every result stays on disk until the coordinator acks it.

A result is written before the first attempt to send it, and deleted only on an ack,
so a crash of either process, or a cut link, loses nothing: the next worker start
re-sends whatever is still here. The spool keeps an in-memory copy of what is on disk,
so asking what is due costs no disk read; only put and ack touch the file.
"""

from __future__ import annotations

import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

from cornerfarm.common import messages, sqlite
from cornerfarm.common.errors import CornerfarmError, DecodeError

SCHEMA = """
CREATE TABLE IF NOT EXISTS results (
    job_id TEXT, attempt INTEGER, body BLOB, stored REAL, PRIMARY KEY (job_id, attempt));
"""
RETRY_FIRST_S = 0.5
RETRY_MAX_S = 10.0


@dataclass
class _Pending:
    result: messages.Result
    tries: int = 0
    next_try: float = 0.0


class Spool:
    """Results waiting for their ack."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(path, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")
            # WAL with synchronous=NORMAL survives a crash of the worker process; after a
            # crash of the whole machine a lost result's job is re-issued by its lease.
            self.conn.execute("PRAGMA synchronous=NORMAL")
            self.conn.executescript(SCHEMA)
            rows = self.conn.execute("SELECT body FROM results ORDER BY stored").fetchall()
        except sqlite3.DatabaseError as exc:
            raise CornerfarmError(f"{path}: cannot open the result spool: {exc}") from exc
        self.path = path
        self.pending: dict[tuple[str, int], _Pending] = {}
        for (body,) in rows:
            try:
                result = messages.decode(body, messages.Result)
            except DecodeError:  # written by another version: keep it on disk, skip it
                continue
            self.pending[(result.job_id, result.attempt)] = _Pending(result)

    def put(self, result: messages.Result) -> None:
        self.put_many([result])

    def put_many(self, results: list[messages.Result]) -> None:
        """Write results in one transaction; they are on disk when this returns."""
        now = time.time()
        rows = [(r.job_id, r.attempt, messages.encode(r), now) for r in results]
        with sqlite.transaction(self.conn):
            self.conn.executemany(
                "INSERT OR REPLACE INTO results (job_id, attempt, body, stored)"
                " VALUES (?, ?, ?, ?)",
                rows,
            )
        for r in results:
            self.pending[(r.job_id, r.attempt)] = _Pending(r)

    def due(self, now: float) -> list[messages.Result]:
        """Results whose next delivery attempt is due, oldest first."""
        return [p.result for p in self.pending.values() if p.next_try <= now]

    def backoff(self, result: messages.Result, now: float) -> None:
        entry = self.pending.get((result.job_id, result.attempt))
        if entry is not None:
            entry.tries += 1
            entry.next_try = now + min(RETRY_MAX_S, RETRY_FIRST_S * 2 ** (entry.tries - 1))

    def ack(self, job_id: str, attempt: int) -> None:
        self.ack_many([(job_id, attempt)])

    def ack_many(self, keys: list[tuple[str, int]]) -> None:
        """Forget acknowledged results (one transaction); unknown keys are ignored."""
        gone = [key for key in keys if self.pending.pop(key, None) is not None]
        if gone:
            with sqlite.transaction(self.conn):
                self.conn.executemany("DELETE FROM results WHERE job_id = ? AND attempt = ?", gone)

    def __len__(self) -> int:
        return len(self.pending)

    def close(self) -> None:
        self.conn.close()
