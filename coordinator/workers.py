"""What the coordinator knows of each worker, in bounded memory.

Anyone on the bus can name a new worker (a job request, a published state), so the
records are capped: a record not heard from for `expiry_s` is forgotten unless its
worker holds a lease or a liveliness token; when the book is full the least recently
heard stranger makes room, and a new name is refused (the caller counts it) only when
every record belongs to a worker with a lease or a token. Pure: time comes in as an
argument.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from cornerfarm.common.messages import WorkerState
from cornerfarm.coordinator.rates import FoldRate

MAX_WORKERS = 4096
"""Worker records kept at most (a lab runs tens of workers)."""
WORKER_EXPIRY_S = 600.0
"""A record silent this long, with no lease and no liveliness token, is forgotten."""


@dataclass
class WorkerRecord:
    seen: float
    asked: int = 0
    """Most jobs it asked for at once: its slots plus any prefetch."""
    reported: int | None = None
    """Game slots, as the worker says of itself (worker-state)."""
    state: WorkerState | None = None

    @property
    def slots(self) -> int:
        """Its game slots (what it reports; else what it asks for at once)."""
        return self.asked if self.reported is None else self.reported


class WorkerBook:
    """Worker id -> WorkerRecord, at most `cap` of them."""

    def __init__(self, cap: int = MAX_WORKERS, expiry_s: float = WORKER_EXPIRY_S) -> None:
        self.cap = cap
        self.expiry_s = expiry_s
        self.records: dict[str, WorkerRecord] = {}
        self.forgotten = 0
        self.folded: dict[str, tuple[int, int]] = {}
        """Worker -> (its results folded, their set plays): the ledger's count, seeded
        from the store at start (`seed`), so that it survives a restart. Only lease
        holders' results fold, so only real workers are here."""

        self.rates: dict[str, FoldRate] = {}
        """Worker -> its recent folds (the lease holders', like `folded`)."""

    def seed(self, folded: dict[str, tuple[int, int]]) -> None:
        self.folded = dict(folded)

    def note_fold(self, worker: str, set_plays: int, now: float) -> None:
        games, plays = self.folded.get(worker, (0, 0))
        self.folded[worker] = (games + 1, plays + set_plays)
        self.rates.setdefault(worker, FoldRate()).add(now, set_plays)

    def rate(self, worker: str, now: float) -> tuple[float, float]:
        """(games per hour, set plays per minute) of its folds of the last minutes."""
        found = self.rates.get(worker)
        return (0.0, 0.0) if found is None else found.per_hour(now)

    def note(self, worker: str, now: float, keep: Callable[[], set[str]]) -> WorkerRecord | None:
        """The record of `worker`, seen at `now`; a new one if there is room, else None.

        `keep` names the workers whose records may not be forgotten (leases, tokens); it
        is asked only when the book is full. Then the silent records are forgotten, else
        the one heard from least recently that `keep` does not name; a worker `keep`
        names is always let in (they are bounded by the liveliness tokens followed), so
        strangers filling the book cannot lock a real worker out."""
        record = self.records.get(worker)
        if record is None:
            if len(self.records) >= self.cap:
                kept = keep()
                if not self.expire(now, kept) and not self._evict(kept) and worker not in kept:
                    return None
            record = self.records[worker] = WorkerRecord(seen=now)
        record.seen = max(record.seen, now)
        return record

    def _evict(self, keep: set[str]) -> bool:
        """Forget the record heard from least recently whose worker `keep` does not name."""
        candidates = [(r.seen, w) for w, r in self.records.items() if w not in keep]
        if not candidates:
            return False
        del self.records[min(candidates)[1]]
        self.forgotten += 1
        return True

    def get(self, worker: str) -> WorkerRecord | None:
        return self.records.get(worker)

    def forget(self, worker: str) -> None:
        self.records.pop(worker, None)

    def expire(self, now: float, keep: set[str]) -> int:
        """Forget the records silent for `expiry_s` whose worker is not in `keep`."""
        stale = [
            w for w, r in self.records.items() if now - r.seen > self.expiry_s and w not in keep
        ]
        for worker in stale:
            del self.records[worker]
        self.forgotten += len(stale)
        return len(stale)

    def total_asked(self) -> int:
        """Jobs the known workers ask for at once: how many the farm can play together."""
        return sum(r.asked for r in self.records.values())

    def total_slots(self) -> int:
        return sum(r.slots for r in self.records.values())

    def __contains__(self, worker: object) -> bool:
        return worker in self.records

    def __iter__(self) -> Iterator[str]:
        return iter(self.records)

    def __len__(self) -> int:
        return len(self.records)


class ShutOut:
    """Workers that get no more games, and why (at most `cap`: the oldest goes first).

    A worker is shut out when a result of its was played with other programs than the
    campaign pins; it is told so on its next request and stops (`worker/node.py`)."""

    def __init__(self, cap: int = MAX_WORKERS) -> None:
        self.cap = cap
        self.reasons: dict[str, str] = {}

    def add(self, worker: str, reason: str) -> None:
        self.reasons.pop(worker, None)
        self.reasons[worker] = reason
        while len(self.reasons) > self.cap:
            del self.reasons[next(iter(self.reasons))]

    def get(self, worker: str) -> str | None:
        return self.reasons.get(worker)

    def __contains__(self, worker: object) -> bool:
        return worker in self.reasons
