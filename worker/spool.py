"""The worker's local spool: every result stays on disk until the coordinator acks it.

A result is written (and fsynced) before the first attempt to send it, and deleted only
on an ack, so a crash of either side, or a cut link, loses nothing: the next worker
start re-sends whatever is still here.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

from cornerfarm.common import messages
from cornerfarm.common.errors import CornerfarmError, DecodeError

SCHEMA = """
CREATE TABLE IF NOT EXISTS results (
    job_id TEXT, attempt INTEGER, body BLOB, stored REAL, tries INTEGER DEFAULT 0,
    next_try REAL DEFAULT 0, PRIMARY KEY (job_id, attempt));
"""
RETRY_FIRST_S = 0.5
RETRY_MAX_S = 10.0


class Spool:
    """Results waiting for their ack."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(path, isolation_level=None)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=FULL")
            self.conn.executescript(SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise CornerfarmError(f"{path}: cannot open the result spool: {exc}") from exc
        self.path = path

    def put(self, result: messages.Result) -> None:
        self.conn.execute(
            "INSERT OR REPLACE INTO results (job_id, attempt, body, stored) VALUES (?, ?, ?, ?)",
            (result.job_id, result.attempt, messages.encode(result), time.time()),
        )

    def due(self, now: float) -> list[messages.Result]:
        """Results whose next delivery attempt is due, oldest first."""
        rows = self.conn.execute(
            "SELECT body FROM results WHERE next_try <= ? ORDER BY stored", (now,)
        ).fetchall()
        out = []
        for (body,) in rows:
            try:
                out.append(messages.decode(body, messages.Result))
            except DecodeError:  # written by another version: keep it, do not crash
                continue
        return out

    def backoff(self, result: messages.Result, now: float) -> None:
        row = self.conn.execute(
            "SELECT tries FROM results WHERE job_id = ? AND attempt = ?",
            (result.job_id, result.attempt),
        ).fetchone()
        tries = (row[0] if row else 0) + 1
        delay = min(RETRY_MAX_S, RETRY_FIRST_S * 2 ** (tries - 1))
        self.conn.execute(
            "UPDATE results SET tries = ?, next_try = ? WHERE job_id = ? AND attempt = ?",
            (tries, now + delay, result.job_id, result.attempt),
        )

    def retry_all_now(self) -> None:
        """After a reconnect, everything is worth sending again at once."""
        self.conn.execute("UPDATE results SET next_try = 0")

    def ack(self, job_id: str, attempt: int) -> None:
        self.conn.execute("DELETE FROM results WHERE job_id = ? AND attempt = ?", (job_id, attempt))

    def __len__(self) -> int:
        return int(self.conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    def close(self) -> None:
        self.conn.close()
