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
    campaign TEXT, job_id TEXT, attempt INTEGER, body BLOB, stored REAL,
    PRIMARY KEY (campaign, job_id, attempt))
"""
"""Keyed by campaign too: job ids start again at j0000001 in every campaign, and a spool
kept across campaigns (a systemd unit's) may hold a result of each under one id."""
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
            _migrate(self.conn)
            self.conn.execute(SCHEMA)
            rows = self.conn.execute("SELECT body FROM results ORDER BY stored").fetchall()
        except sqlite3.DatabaseError as exc:
            raise CornerfarmError(f"{path}: cannot open the result spool: {exc}") from exc
        self.path = path
        self.pending: dict[tuple[str, str, int], _Pending] = {}
        for (body,) in rows:
            try:
                result = messages.decode(body, messages.Result)
            except DecodeError:  # written by another version: keep it on disk, skip it
                continue
            self.pending[_key(result)] = _Pending(result)

    def put(self, result: messages.Result) -> None:
        self.put_many([result])

    def put_many(self, results: list[messages.Result]) -> None:
        """Write results in one transaction; they are on disk when this returns."""
        now = time.time()
        rows = [(*_key(r), messages.encode(r), now) for r in results]
        with sqlite.transaction(self.conn):
            self.conn.executemany(
                "INSERT OR REPLACE INTO results (campaign, job_id, attempt, body, stored)"
                " VALUES (?, ?, ?, ?, ?)",
                rows,
            )
        for r in results:
            self.pending[_key(r)] = _Pending(r)

    def due(self, now: float) -> list[messages.Result]:
        """Results whose next delivery attempt is due, oldest first."""
        return [p.result for p in self.pending.values() if p.next_try <= now]

    def backoff(self, result: messages.Result, now: float) -> None:
        entry = self.pending.get(_key(result))
        if entry is not None:
            entry.tries += 1
            entry.next_try = now + min(RETRY_MAX_S, RETRY_FIRST_S * 2 ** (entry.tries - 1))

    def ack(self, result: messages.Result) -> None:
        self.ack_many([result])

    def ack_many(self, results: list[messages.Result]) -> None:
        """Forget acknowledged results (one transaction): each the very result that an
        ack answered, campaign and all; one no longer spooled is ignored."""
        gone = [key for key in map(_key, results) if self.pending.pop(key, None) is not None]
        if gone:
            with sqlite.transaction(self.conn):
                self.conn.executemany(
                    "DELETE FROM results WHERE campaign = ? AND job_id = ? AND attempt = ?", gone
                )

    def __len__(self) -> int:
        return len(self.pending)

    def close(self) -> None:
        self.conn.close()


def _key(result: messages.Result) -> tuple[str, str, int]:
    return result.campaign, result.job_id, result.attempt


def _migrate(conn: sqlite3.Connection) -> None:
    """A spool of the first layout (keyed by job and attempt alone) moved to this one; a
    row that does not decode stays behind, in results_v1, as such rows always have."""
    columns = [row[1] for row in conn.execute("PRAGMA table_info(results)")]
    if not columns or "campaign" in columns:
        return
    with sqlite.transaction(conn):
        conn.execute("ALTER TABLE results RENAME TO results_v1")
        conn.execute(SCHEMA)
        old = conn.execute("SELECT job_id, attempt, body, stored FROM results_v1").fetchall()
        for job_id, attempt, body, stored in old:
            try:
                campaign = messages.decode(body, messages.Result).campaign
            except DecodeError:
                continue
            conn.execute("INSERT OR REPLACE INTO results VALUES (?, ?, ?, ?, ?)",
                         (campaign, job_id, attempt, body, stored))  # fmt: skip
            conn.execute("DELETE FROM results_v1 WHERE job_id = ? AND attempt = ?",
                         (job_id, attempt))  # fmt: skip
        if conn.execute("SELECT COUNT(*) FROM results_v1").fetchone()[0] == 0:
            conn.execute("DROP TABLE results_v1")
