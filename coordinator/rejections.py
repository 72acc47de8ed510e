"""Which refused messages the store keeps whole, and which it counts together.

Every refusal is counted. The first `kept` of each kind (the bus key it came on) in
each minute are kept one row each, with their reason, which is what an operator reads;
the rest of that minute are summed into one row per kind, written when the minute is
over. A flood of hostile messages costs one row per kind and minute, not one per
message. Pure: time comes in as an argument; the engine writes the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

KEPT_PER_MINUTE = 20
"""Refusals of one kind kept whole per minute; beyond, counted in one summary row."""

Row = tuple[float, str, str, int]
"""(at, key, reason, count): a row of the store's rejections table."""


@dataclass
class _Overflow:
    count: int
    last_at: float
    last_reason: str


class RejectionLog:
    def __init__(self, kept: int = KEPT_PER_MINUTE) -> None:
        self.kept = kept
        self.minute = -math.inf
        self.kept_this_minute: dict[str, int] = {}
        self.overflow: dict[str, _Overflow] = {}

    def add(self, key: str, reason: str, now: float) -> tuple[list[Row], bool]:
        """The rows to write for one refusal at `now` (perhaps none yet), and whether
        this refusal is kept whole (else it is only counted, for now)."""
        rows = self.roll(now)
        kept = self.kept_this_minute.get(key, 0)
        if kept < self.kept:
            self.kept_this_minute[key] = kept + 1
            rows.append((now, key, reason, 1))
            return rows, True
        over = self.overflow.get(key)
        if over is None:
            self.overflow[key] = _Overflow(1, now, reason)
        else:
            over.count += 1
            over.last_at, over.last_reason = now, reason
        return rows, False

    def roll(self, now: float) -> list[Row]:
        """Summary rows of a minute that is over by `now` (none while it lasts)."""
        minute = math.floor(now / 60.0)
        if minute == self.minute:
            return []
        self.minute = minute
        self.kept_this_minute = {}
        return self.flush()

    def flush(self) -> list[Row]:
        """Summary rows of the refusals counted so far and not yet written."""
        rows = [
            (
                over.last_at,
                key,
                f"{over.count} more refused within the minute; the last: {over.last_reason}",
                over.count,
            )
            for key, over in sorted(self.overflow.items())
        ]
        self.overflow = {}
        return rows
