"""The campaign database (SQLite, WAL): every piece of the coordinator's state.

One writer (the coordinator's state thread) and any number of read-only readers
(`cornerfarm table`, `plot`, `select`). A result is folded by inserting it into the
ledger, whose primary key is the job id, and adding it to the posterior counts in the
same transaction: a job can be folded once only, and the posteriors always equal the
ledger's sums. Commits use synchronous=FULL, so a fold is on disk before it is acked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import sqlite3
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cornerfarm.common import sqlite
from cornerfarm.common.campaign.fingerprint import changes, fingerprint_body, legacy_digest
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import StoreError
from cornerfarm.common.stats.association import Association, AssociationReason
from cornerfarm.coordinator.schema import (  # noqa: F401 (the store's API)
    JOB_STATES,
    LIVE_STATES,
    SCHEMA,
    SCHEMA_VERSION,
    SELECT_JOBS,
    JobCounts,
    JobRow,
    JobState,
    LedgerEntry,
    upgrade,
    write_campaign,
)

log = logging.getLogger(__name__)

ASSOCIATION_STATUS = "best"
"""The association table's status column (read by the Selector): always the chosen one."""


class Store:
    """The campaign database. Open with `Store.create_or_resume` or `Store.read_only`."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn = conn
        self.path = path
        self.counts = JobCounts()
        self.recount()

    def recount(self) -> None:
        """Rebuild the in-memory job counts from the table."""
        counts = JobCounts()
        rows = self.conn.execute(
            "SELECT cluster, formation, opponent, state, COUNT(*), MAX(seq), SUM(failures)"
            " FROM jobs GROUP BY cluster, formation, opponent, state"
        )
        for cluster, formation, opponent, state, count, top, failures in rows:
            counts.add(cluster, formation, opponent, state, count)
            counts.next_seq = max(counts.next_seq, int(top) + 1)
            counts.failed_attempts[(cluster, formation)] += int(failures or 0)
        for cluster, formation, opponent, reason in self.conn.execute(
            "SELECT cluster, formation, opponent, reason FROM flagged"
        ):
            counts.flagged.setdefault(cluster, {})[(formation, opponent)] = reason
        self.counts = counts

    # -- opening ---------------------------------------------------------------------
    @classmethod
    def create_or_resume(cls, path: Path, campaign: Campaign) -> Store:
        """Open the campaign's database, creating it; refuse one of another campaign."""
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute("PRAGMA busy_timeout=5000")
            conn.executescript(SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: cannot open as a campaign database: {exc}") from exc
        store = cls(conn, path)
        existing = store.meta("fingerprint")
        if existing is None:
            store._initialise(campaign)
            return store
        if existing != campaign.fingerprint and not store._legacy_match(existing, campaign):
            raise StoreError(store._refusal(existing, campaign))
        store._upgrade(campaign)
        return store

    def _legacy_match(self, existing: str, campaign: Campaign) -> bool:
        """A schema-1 database carries the older, narrower fingerprint."""
        return self.meta("fingerprint_body") is None and existing == legacy_digest(campaign)

    def _refusal(self, existing: str, campaign: Campaign) -> str:
        """Why this database is not this campaign's: each changed key, or the names."""
        stored = self.meta("fingerprint_body")
        if stored is not None and self.meta("campaign") == campaign.name:
            changed = changes(json.loads(stored), fingerprint_body(campaign))
            return (
                f"{self.path} holds campaign {campaign.name!r} with other settings; resuming "
                "it would mix games of two campaigns. Changed since it was created:\n  "
                + "\n  ".join(changed)
                + "\nPut the settings back, or use another store path for the new campaign."
            )
        return (
            f"{self.path} holds campaign {self.meta('campaign')!r} "
            f"(fingerprint {existing}), not this campaign {campaign.name!r} "
            f"(fingerprint {campaign.fingerprint}): use another store path or remove it"
        )

    @classmethod
    def read_only(cls, path: Path) -> Store:
        """Open for reading while a coordinator may be writing."""
        if not Path(path).exists():
            raise StoreError(f"{path}: no such campaign database")
        try:
            conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, check_same_thread=False)
            conn.execute("PRAGMA busy_timeout=5000")
            conn.execute("SELECT value FROM meta WHERE key = 'fingerprint'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: not a campaign database: {exc}") from exc
        return cls(conn, Path(path))

    def _upgrade(self, campaign: Campaign) -> None:
        """Refuse a database of a newer cornerfarm; upgrade one of an older schema."""
        raw = self.meta("schema") or "1"
        found = int(raw) if raw.isdigit() else -1
        if found == SCHEMA_VERSION:
            return
        if not 1 <= found < SCHEMA_VERSION:
            raise StoreError(
                f"{self.path} has database schema {raw!r}; this cornerfarm reads schemas 1 to "
                f"{SCHEMA_VERSION}: open it with the cornerfarm that wrote it"
            )
        with self.transaction():
            for step in upgrade(self.conn, found):
                log.warning("store: %s: upgraded, %s", self.path, step)
            if self.meta("fingerprint_body") is None:
                self.set_meta("fingerprint", campaign.fingerprint)
                self.set_meta("fingerprint_body", json.dumps(fingerprint_body(campaign)))
                log.warning(
                    "store: %s: upgraded, the campaign's full fingerprint stored", self.path
                )
        self.recount()

    def close(self) -> None:
        self.conn.close()

    def _initialise(self, campaign: Campaign) -> None:
        with self.transaction():
            write_campaign(self.conn, campaign, created=time.time())

    @contextmanager
    def savepoint(self) -> Iterator[None]:
        """One event's writes inside the batch's transaction: undone alone if it fails."""
        try:
            with sqlite.savepoint(self.conn):
                yield
        except BaseException:
            self.recount()  # the counts followed writes that were rolled back
            raise

    @contextmanager
    def transaction(self) -> Iterator[None]:
        """One durable commit for everything inside (group commit of many folds)."""
        try:
            with sqlite.transaction(self.conn, immediate=True):
                yield
        except BaseException:
            self.recount()  # the counts followed writes that were rolled back
            raise

    # -- meta ------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self.conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        self.conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    # -- jobs ------------------------------------------------------------------------
    def add_job(
        self,
        cluster: str,
        formation: str,
        opponent: str,
        seed_base: int,
        fixed_seed: bool,
        now: float,
    ) -> JobRow:
        seq = self.counts.next_seq
        job_id = f"j{seq:07d}"
        seed = (
            seed_base if fixed_seed else self._pairing_seed(seed_base, cluster, formation, opponent)
        )
        self.conn.execute(
            "INSERT INTO jobs (job_id, seq, cluster, formation, opponent, seed, attempt, state,"
            " worker, lease_expires, failures, created, updated)"
            " VALUES (?, ?, ?, ?, ?, ?, 0, 'queued', NULL, NULL, 0, ?, ?)",
            (job_id, seq, cluster, formation, opponent, seed, now, now),
        )
        self.counts.add(cluster, formation, opponent, JobState.QUEUED)
        self.counts.next_seq = seq + 1
        return JobRow(
            job_id, seq, cluster, formation, opponent, seed, 0, JobState.QUEUED, None, None, 0
        )

    def _pairing_seed(self, seed_base: int, cluster: str, formation: str, opponent: str) -> int:
        """The seed of the n-th game of one (cluster, formation, opponent) pairing.

        It depends on the pairing and n alone, not on the order in which clusters asked
        for games, so a campaign's results do not depend on timing, retries or faults.
        """
        nth = self.counts.created[(cluster, formation, opponent)]
        key = json.dumps([seed_base, cluster, formation, opponent, nth])
        return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "big") % (2**31 - 1)

    def job(self, job_id: str) -> JobRow | None:
        row = self.conn.execute(
            SELECT_JOBS + " WHERE job_id = ?",
            (job_id,),
        ).fetchone()
        return None if row is None else _job_row(row)

    def jobs(self, state: str | None = None) -> list[JobRow]:
        rows = (
            self.conn.execute(SELECT_JOBS + " WHERE state = ? ORDER BY seq", (state,))
            if state
            else self.conn.execute(SELECT_JOBS + " ORDER BY seq")
        )
        return [_job_row(r) for r in rows]

    def queued(self, limit: int) -> list[JobRow]:
        """The `limit` oldest queued jobs."""
        rows = self.conn.execute(
            SELECT_JOBS + " WHERE state = 'queued' ORDER BY seq LIMIT ?",
            (limit,),
        )
        return [_job_row(r) for r in rows]

    def lease(self, job: JobRow | str, worker: str, expires: float, now: float) -> JobRow:
        """Hand a queued job to `worker` as a new attempt."""
        row = job if isinstance(job, JobRow) else self.job(job)
        if row is None:
            raise StoreError(f"no job {job!r} to lease")
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'leased', attempt = attempt + 1, worker = ?,"
            " lease_expires = ?, updated = ? WHERE job_id = ? AND state = 'queued'",
            (worker, expires, now, row.job_id),
        )
        if cur.rowcount != 1:
            raise StoreError(f"job {row.job_id} is not queued and cannot be leased")
        self.counts.move(
            row
            if row.state == JobState.QUEUED
            else dataclasses.replace(row, state=JobState.QUEUED),
            JobState.LEASED,
        )
        return JobRow(  # not dataclasses.replace: this is the hot path
            row.job_id,
            row.seq,
            row.cluster,
            row.formation,
            row.opponent,
            row.seed,
            row.attempt + 1,
            JobState.LEASED,
            worker,
            expires,
            row.failures,
        )

    def queued_count(self) -> int:
        return self.counts.by_state[JobState.QUEUED]

    def leased_to(self, worker: str) -> list[JobRow]:
        rows = self.conn.execute(
            SELECT_JOBS + " WHERE worker = ? AND state = 'leased'",
            (worker,),
        )
        return [_job_row(r) for r in rows]

    def renew(self, job_id: str, attempt: int, worker: str, expires: float) -> bool:
        cur = self.conn.execute(
            "UPDATE jobs SET lease_expires = ? WHERE job_id = ? AND attempt = ? AND worker = ?"
            " AND state = 'leased'",
            (expires, job_id, attempt, worker),
        )
        return cur.rowcount == 1

    def requeue(self, job_id: str, now: float, error: str | None = None) -> None:
        """Put a leased job back in the queue (lease lost, worker gone)."""
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'queued', worker = NULL, lease_expires = NULL,"
            " last_error = COALESCE(?, last_error), updated = ?"
            " WHERE job_id = ? AND state = 'leased'",
            (error, now, job_id),
        )
        if cur.rowcount == 1:  # leased -> queued: still in flight, only the state moves
            self.counts.by_state[JobState.LEASED] -= 1
            self.counts.by_state[JobState.QUEUED] += 1

    def retry(self, job: JobRow, error: str, now: float) -> None:
        """A game that failed: the job goes back in the queue, its failure counted."""
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'queued', worker = NULL, lease_expires = NULL,"
            " failures = failures + 1, last_error = ?, updated = ?"
            " WHERE job_id = ? AND state = 'leased'",
            (error, now, job.job_id),
        )
        if cur.rowcount == 1:
            self.counts.by_state[JobState.LEASED] -= 1
            self.counts.by_state[JobState.QUEUED] += 1
            self.counts.failed_attempts[(job.cluster, job.formation)] += 1

    def give_up(self, job: JobRow, reason: str, now: float) -> None:
        """A job that failed too often: mark it failed and flag its pairing."""
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'failed', failures = failures + 1, last_error = ?,"
            " worker = NULL, lease_expires = NULL, updated = ? WHERE job_id = ?",
            (reason, now, job.job_id),
        )
        if cur.rowcount == 1:
            self.counts.move(job, JobState.FAILED)
            self.counts.failed_attempts[(job.cluster, job.formation)] += 1
        self.conn.execute(
            "INSERT OR REPLACE INTO flagged VALUES (?, ?, ?, ?, ?)",
            (job.cluster, job.formation, job.opponent, reason, now),
        )
        self.counts.flagged.setdefault(job.cluster, {})[(job.formation, job.opponent)] = reason

    def fold(
        self,
        job: JobRow,
        n: int,
        k: int,
        outcomes: dict[str, int],
        worker: str,
        provenance: dict[str, Any] | str,
        now: float,
    ) -> None:
        """Record one job's result in the ledger and its posterior, exactly once.
        `provenance` may come already as its JSON text."""
        self.conn.execute(
            "INSERT INTO ledger VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                job.job_id,
                job.attempt,
                job.cluster,
                job.formation,
                job.opponent,
                n,
                k,
                json.dumps(outcomes),
                worker,
                provenance if isinstance(provenance, str) else json.dumps(provenance),
                now,
            ),
        )
        self.conn.execute(
            "UPDATE posteriors SET games = games + 1, n = n + ?, k = k + ?"
            " WHERE cluster = ? AND formation = ?",
            (n, k, job.cluster, job.formation),
        )
        self.conn.execute(
            "UPDATE jobs SET state = 'done', lease_expires = NULL, updated = ? WHERE job_id = ?",
            (now, job.job_id),
        )
        self.counts.move(job, JobState.DONE)

    def cancel_queued(
        self, cluster: str, now: float, pairing: tuple[str, str] | None = None
    ) -> int:
        """Queued jobs no longer needed: all of a finished cluster's, or those of one
        (formation, opponent) pairing whose games fail."""
        if pairing is None:
            cur = self.conn.execute(
                "UPDATE jobs SET state = 'cancelled', last_error = 'cluster finished',"
                " updated = ? WHERE cluster = ? AND state = 'queued'",
                (now, cluster),
            )
        else:
            cur = self.conn.execute(
                "UPDATE jobs SET state = 'cancelled', last_error = 'pairing flagged',"
                " updated = ? WHERE cluster = ? AND formation = ? AND opponent = ?"
                " AND state = 'queued'",
                (now, cluster, *pairing),
            )
        if cur.rowcount:  # rare (a cluster's end): recounting is simpler than tracking
            self.recount()
        return cur.rowcount

    def counts_by_state(self) -> dict[str, int]:
        return {state: c for state, c in sorted(self.counts.by_state.items()) if c > 0}

    def in_flight(self, cluster: str) -> dict[str, int]:
        """formation -> jobs of the cluster queued or leased."""
        return {f: c for (cl, f), c in sorted(self.counts.live.items()) if cl == cluster and c > 0}

    def in_flight_by_team(self, cluster: str) -> dict[tuple[str, str], int]:
        return {
            (f, o): c
            for (cl, f, o), c in sorted(self.counts.live_by_team.items())
            if cl == cluster and c > 0
        }

    def given_up_by_team(self, cluster: str) -> dict[tuple[str, str], int]:
        """Jobs that failed too often (not those cancelled when their cluster finished)."""
        rows = self.conn.execute(
            "SELECT formation, opponent, COUNT(*) FROM jobs WHERE cluster = ? AND state = 'failed'"
            " GROUP BY formation, opponent",
            (cluster,),
        )
        return {(f, o): c for f, o, c in rows}

    def failed_attempts(self, cluster: str) -> dict[str, int]:
        """formation -> games of the cluster that were played and failed."""
        return {f: c for (cl, f), c in self.counts.failed_attempts.items() if cl == cluster}

    def flagged_pairings(self, cluster: str) -> dict[tuple[str, str], str]:
        """(formation, opponent) -> why: pairings whose games failed too often."""
        return dict(self.counts.flagged.get(cluster, {}))

    def next_opponent_index(self, cluster: str, formation: str) -> int:
        return self.counts.created_by_formation[(cluster, formation)]

    # -- posteriors and decisions ----------------------------------------------------
    def posteriors(self, cluster: str | None = None) -> dict[tuple[str, str], tuple[int, int, int]]:
        sql = (
            "SELECT p.cluster, p.formation, p.games, p.n, p.k FROM posteriors p"
            " JOIN formations f ON f.name = p.formation"
        )
        rows = (
            self.conn.execute(sql + " WHERE p.cluster = ? ORDER BY f.position", (cluster,))
            if cluster is not None
            else self.conn.execute(sql + " ORDER BY f.position")
        )
        return {(c, f): (g, n, k) for c, f, g, n, k in rows}

    def ledger_sums(self) -> dict[tuple[str, str], tuple[int, int, int]]:
        rows = self.conn.execute(
            "SELECT cluster, formation, COUNT(*), SUM(n), SUM(k) FROM ledger"
            " GROUP BY cluster, formation"
        )
        return {(c, f): (g, n, k) for c, f, g, n, k in rows}

    def ledger(self) -> list[LedgerEntry]:
        rows = self.conn.execute(
            "SELECT job_id, attempt, cluster, formation, opponent, n, k, outcomes, worker,"
            " provenance FROM ledger ORDER BY job_id"
        )
        return [
            LedgerEntry(
                r[0], r[1], r[2], r[3], r[4], r[5], r[6], json.loads(r[7]), r[8], json.loads(r[9])
            )
            for r in rows
        ]

    def per_team_sums(self) -> dict[tuple[str, str, str], tuple[int, int, int]]:
        """(cluster, opponent, formation) -> (games, n, k), straight from the ledger."""
        rows = self.conn.execute(
            "SELECT cluster, opponent, formation, COUNT(*), SUM(n), SUM(k) FROM ledger"
            " GROUP BY cluster, opponent, formation"
        )
        return {(c, o, f): (g, n, k) for c, o, f, g, n, k in rows}

    def decided(self, cluster: str) -> list[tuple[str, str, str, str]]:
        rows = self.conn.execute(
            "SELECT better, worse, verdict, detail FROM decided WHERE cluster = ?"
            " ORDER BY decided_at, better, worse",
            (cluster,),
        )
        return list(rows)

    def add_decided(
        self, cluster: str, decisions: Iterable[tuple[str, str, str, str]], now: float
    ) -> None:
        for better, worse, verdict, detail in decisions:
            self.conn.execute(
                "INSERT OR IGNORE INTO decided VALUES (?, ?, ?, ?, ?, ?)",
                (cluster, better, worse, verdict, detail, now),
            )

    def set_association(self, row: Association) -> None:
        self.conn.execute(
            "INSERT OR REPLACE INTO association VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                row.cluster,
                row.formation,
                row.mean,
                row.hdi[0],
                row.hdi[1],
                row.ratio,
                row.games,
                ASSOCIATION_STATUS,
                str(row.reason),
                json.dumps(list(row.ranking)),
            ),
        )

    def association(self) -> list[Association]:
        rows = self.conn.execute(
            "SELECT a.cluster, formation, mean, hdi_lo, hdi_hi, ratio, games, status, reason,"
            " ranking FROM association a ORDER BY a.cluster"
        )
        return [
            Association(
                r[0],
                r[1],
                r[2],
                (r[3], r[4]),
                r[5],
                r[6],
                AssociationReason(r[8]),
                tuple(json.loads(r[9] or "[]")),
            )
            for r in rows
        ]

    def flagged(self) -> list[tuple[str, str, str, str]]:
        return list(
            self.conn.execute(
                "SELECT cluster, formation, opponent, reason FROM flagged ORDER BY cluster"
            )
        )

    # -- rejections ------------------------------------------------------------------
    def add_rejections(self, rows: Iterable[tuple[float, str, str]]) -> None:
        self.conn.executemany("INSERT INTO rejections VALUES (?, ?, ?)", rows)

    def rejection_count(self) -> int:
        return int(self.conn.execute("SELECT COUNT(*) FROM rejections").fetchone()[0])

    # -- the campaign as stored ------------------------------------------------------
    def opponents(self) -> list[tuple[str, str]]:
        return list(
            self.conn.execute(
                "SELECT name, cluster FROM opponents WHERE played = 1 ORDER BY position"
            )
        )

    def clusters(self) -> list[str]:
        rows = self.conn.execute(
            "SELECT cluster, MIN(position) p FROM opponents WHERE played = 1"
            " GROUP BY cluster ORDER BY p"
        )
        return [r[0] for r in rows]


_STATE_OF = {state.value: state for state in JobState}
"""A dict lookup: Enum's own call costs ten times more, and this is the hot path."""


def _job_row(r: tuple[Any, ...]) -> JobRow:
    return JobRow(r[0], r[1], r[2], r[3], r[4], r[5], r[6], _STATE_OF[r[7]], r[8], r[9], r[10])
