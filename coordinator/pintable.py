"""The pins table: what every result of the campaign must have been played with.

A pin is the campaign's own (its `pins:` section) or learnt from the first folded result
that reports its item (`common/campaign/pins.py`); the store holds one PinTable.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable


class PinTable:
    """item -> value, and where each pin comes from."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def get(self, items: Iterable[str] | None = None) -> dict[str, tuple[str, str]]:
        """item -> (value, where the pin comes from), for `items` (None: every pin)."""
        rows = self.conn.execute("SELECT item, value, worker, job_id FROM pins ORDER BY item")
        wanted = None if items is None else set(items)
        return {
            item: (value, "the campaign" if worker is None else f"worker {worker} (job {job_id})")
            for item, value, worker, job_id in rows
            if wanted is None or item in wanted
        }

    def pin_campaign(self, pins: dict[str, str], now: float) -> list[tuple[str, str, str]]:
        """Store the campaign's own pins over any learnt ones; (item, learnt, pinned) of
        each learnt pin it replaced with another value."""
        learnt = {item: value for item, (value, _) in self.get().items()}
        replaced = [(i, learnt[i], v) for i, v in pins.items() if learnt.get(i, v) != v]
        self.conn.executemany(
            "INSERT OR REPLACE INTO pins VALUES (?, ?, NULL, NULL, ?)",
            [(item, value, now) for item, value in pins.items()],
        )
        return replaced

    def learn(self, pins: dict[str, str], worker: str, job_id: str, now: float) -> None:
        """Pins learnt from a folded result (an item pinned already keeps its pin)."""
        self.conn.executemany(
            "INSERT OR IGNORE INTO pins VALUES (?, ?, ?, ?, ?)",
            [(item, value, worker, job_id, now) for item, value in pins.items()],
        )

    def forget_learnt_from(self, worker: str) -> int:
        """Forget the pins `worker`'s results set (its results were excluded)."""
        return self.conn.execute("DELETE FROM pins WHERE worker = ?", (worker,)).rowcount
