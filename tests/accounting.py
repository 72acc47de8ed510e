"""The books of a farm run: games played by workers against games folded by the coordinator.

Workers log every game they finish (`worker W: game JOB (...): K of N corner kicks
succeeded`); the coordinator's
ledger holds every game it counted. A run loses nothing and doubles nothing when every
ledger entry was played by the worker it names, every played game is in the ledger
unless its job was re-issued (then another attempt counts, exactly once), no result is
left unacknowledged in a spool, and the posteriors are the ledger's sums.
"""

from __future__ import annotations

import json
import re
import sqlite3
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

from cornerfarm.coordinator.store import Store

PLAYED = re.compile(r"worker (\S+): game (j\d+) \([^)]*\): (\d+) of (\d+) [a-z -]+ succeeded")


@dataclass(frozen=True)
class Books:
    played: int
    """Games workers finished with a result (from their logs)."""
    folded: int
    """Ledger entries."""
    reissued_jobs: int
    """Jobs handed out more than once (attempt >= 2)."""
    reissues: int
    """Extra attempts in all (sum of attempt - 1)."""
    rejected: int
    """Messages the coordinator refused and counted."""
    spooled: int
    """Results still waiting for an ack in the workers' spools."""
    lost: int
    """Games played, not re-issued, yet not in the ledger; plus spooled results; plus
    done jobs without a ledger entry. Must be 0."""
    doubled: int
    """Posterior games beyond the ledger, ledger entries not played by their worker,
    and played games whose posterior differs from the ledger. Must be 0."""
    impossible: int
    """Ledger entries no game could have produced: more than the campaign's corner
    kicks, k above n, outcome counts that do not add up to n, or k not the successes
    among them. Must be 0."""

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def played_games(logs: Iterable[Path]) -> list[tuple[str, str, int, int]]:
    """(worker, job, k, n) of every game the logs say was finished with a result.

    A worker may play two attempts of one job (it was re-issued, and came back to it).
    """
    out: list[tuple[str, str, int, int]] = []
    for log in logs:
        for match in PLAYED.finditer(log.read_text(errors="replace")):
            out.append((match[1], match[2], int(match[3]), int(match[4])))
    return out


def spooled_results(spools: Iterable[Path]) -> int:
    total = 0
    for spool in spools:
        if spool.exists():
            with sqlite3.connect(f"file:{spool}?mode=ro", uri=True) as conn:
                total += int(conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])
    return total


def books(db: Path, logs: Iterable[Path], spools: Iterable[Path]) -> Books:
    """Close the books of one run (after every process has stopped)."""
    played = played_games(logs)
    store = Store.read_only(db)
    try:
        ledger = {(e.job_id, e.worker, e.k, e.n) for e in store.ledger()}
        attempts = dict(store.conn.execute("SELECT job_id, attempt FROM jobs").fetchall())
        done = {r[0] for r in store.conn.execute("SELECT job_id FROM jobs WHERE state = 'done'")}
        games_in_posteriors = sum(v[0] for v in store.posteriors().values())
        sums_match = {k: v for k, v in store.posteriors().items() if v[0] > 0} == (
            store.ledger_sums()
        )
        rejected = store.rejection_count()
        decisive = json.loads(store.meta("fingerprint_body") or "{}")
        corners, success = decisive["games.corner_kicks"], set(decisive["games.success"])
        impossible = sum(
            1
            for e in store.ledger()
            if not 0 <= e.k <= e.n <= corners
            or sum(e.outcomes.values()) != e.n
            or sum(c for o, c in e.outcomes.items() if o in success) != e.k
        )
    finally:
        store.close()
    ledger_jobs = {job for job, *_ in ledger}
    played_keyed = {(job, worker, k, n) for worker, job, k, n in played}
    lost_games = {
        job for job, *_ in played_keyed if job not in ledger_jobs and attempts.get(job, 0) < 2
    }
    spooled = spooled_results(spools)
    unplayed = ledger - played_keyed
    return Books(
        played=len(played),
        folded=len(ledger),
        reissued_jobs=sum(1 for a in attempts.values() if a >= 2),
        reissues=sum(max(a - 1, 0) for a in attempts.values()),
        rejected=rejected,
        spooled=spooled,
        lost=len(lost_games) + spooled + len(done - ledger_jobs),
        doubled=max(games_in_posteriors - len(ledger), 0)
        + len(unplayed)
        + (0 if sums_match else 1),
        impossible=impossible,
    )


FIGURES_ENV = "CORNERFARM_FIGURES"
"""If set, each fault scenario appends its figures (one JSON line) to this file."""


def record(scenario: str, faults: int, books_: Books, **extra: object) -> None:
    """Append a scenario's figures for scripts/reliability.py (no-op unless asked)."""
    import json
    import os

    target = os.environ.get(FIGURES_ENV)
    if not target:
        return
    line = {"scenario": scenario, "faults": faults, **books_.as_dict(), **extra}
    with open(target, "a") as out:
        out.write(json.dumps(line) + "\n")
