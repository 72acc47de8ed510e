"""The jobs table: every write of a job's state, with the in-memory counts that follow it.

The store holds one JobTable (`Store.jobs`), which alone writes the jobs table. The state
thread is the store's only writer, so every write here updates `counts`
(`schema.JobCounts`) in the same step, and `recount` rebuilds them from the tables on
open and after a rollback.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sqlite3
from typing import Any

from cornerfarm.common.errors import StoreError
from cornerfarm.coordinator.schema import SELECT_JOBS, JobCounts, JobRow, JobState

NOT_NEEDED = "not needed any more"
"""How the last error of a job cancelled while leased begins: its last attempt was played
or stopped, never re-queued (`JobTable.reissue_count` counts on it)."""


class JobTable:
    """Jobs: queued, leased, retried, given up, cancelled; and the counts that follow."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn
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
        turn = self.counts.created_by_cluster[cluster]
        job_id = f"j{seq:07d}"
        seed = (
            seed_base if fixed_seed else self._pairing_seed(seed_base, cluster, formation, opponent)
        )
        self.conn.execute(
            "INSERT INTO jobs (job_id, seq, cluster, formation, opponent, seed, attempt, state,"
            " worker, lease_expires, failures, created, updated, turn)"
            " VALUES (?, ?, ?, ?, ?, ?, 0, 'queued', NULL, NULL, 0, ?, ?, ?)",
            (job_id, seq, cluster, formation, opponent, seed, now, now, turn),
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

    def rows(self, state: str | None = None) -> list[JobRow]:
        rows = (
            self.conn.execute(SELECT_JOBS + " WHERE state = ? ORDER BY seq", (state,))
            if state
            else self.conn.execute(SELECT_JOBS + " ORDER BY seq")
        )
        return [_job_row(r) for r in rows]

    def queued(self, limit: int) -> list[JobRow]:
        """The `limit` queued jobs to lease next: by turn within their cluster, then age.

        Clusters take turns: the n-th job of every cluster goes before the (n+1)-th of
        any, so a farm smaller than one cluster's block still gives every cluster its
        first games at once, instead of playing one cluster's whole block first."""
        rows = self.conn.execute(
            SELECT_JOBS + " WHERE state = 'queued' ORDER BY turn, seq LIMIT ?",
            (limit,),
        )
        return [_job_row(r) for r in rows]

    def lease(
        self, job: JobRow | str, worker: str, expires: float, now: float, token: str
    ) -> JobRow:
        """Hand a queued job to `worker` as a new attempt, whose secret is `token`."""
        row = job if isinstance(job, JobRow) else self.job(job)
        if row is None:
            raise StoreError(f"no job {job!r} to lease")
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'leased', attempt = attempt + 1, worker = ?,"
            " lease_expires = ?, updated = ?, token = ? WHERE job_id = ? AND state = 'queued'",
            (worker, expires, now, token, row.job_id),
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
            token,
        )

    def queued_count(self) -> int:
        return self.counts.by_state[JobState.QUEUED]

    def leased_to(self, worker: str) -> list[JobRow]:
        rows = self.conn.execute(
            SELECT_JOBS + " WHERE worker = ? AND state = 'leased'",
            (worker,),
        )
        return [_job_row(r) for r in rows]

    def lease_holders(self) -> set[str]:
        """Workers that hold at least one lease."""
        rows = self.conn.execute("SELECT DISTINCT worker FROM jobs WHERE state = 'leased'")
        return {worker for (worker,) in rows}

    def renew(self, job_id: str, attempt: int, worker: str, expires: float) -> bool:
        cur = self.conn.execute(
            "UPDATE jobs SET lease_expires = ? WHERE job_id = ? AND attempt = ? AND worker = ?"
            " AND state = 'leased'",
            (expires, job_id, attempt, worker),
        )
        return cur.rowcount == 1

    def extend_leases(self, expires: float) -> int:
        """Every leased job's lease now runs to `expires` (a coordinator's restart)."""
        return self.conn.execute(
            "UPDATE jobs SET lease_expires = ? WHERE state = 'leased'", (expires,)
        ).rowcount

    def requeue(self, job_id: str, now: float, error: str | None = None) -> None:
        """Put a leased job back in the queue (lease lost, worker gone)."""
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'queued', worker = NULL, lease_expires = NULL, token = NULL,"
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
            "UPDATE jobs SET state = 'queued', worker = NULL, lease_expires = NULL, token = NULL,"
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
            " worker = NULL, lease_expires = NULL, token = NULL, updated = ? WHERE job_id = ?",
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

    def cancel_queued(
        self,
        cluster: str,
        now: float,
        pairing: tuple[str, str] | None = None,
        formation: str | None = None,
    ) -> int:
        """Queued jobs no longer needed: all of a finished cluster's, those of a formation
        retired in it, or those of one (formation, opponent) pairing whose games fail."""
        where, args, why = "cluster = ?", [cluster], "cluster finished"
        if pairing is not None:
            where, args, why = (
                where + " AND formation = ? AND opponent = ?",
                [cluster, *pairing],
                "pairing flagged",
            )
        elif formation is not None:
            where, args, why = (
                where + " AND formation = ?",
                [cluster, formation],
                "formation retired",
            )
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'cancelled', last_error = ?, updated = ?"
            f" WHERE {where} AND state = 'queued'",
            (why, now, *args),
        )
        if cur.rowcount:  # rare (a cluster's end): recounting is simpler than tracking
            self.recount()
        return cur.rowcount

    def cancel_leased(self, job: JobRow, why: str, now: float) -> bool:
        """A leased job whose game nobody needs any more (stopped, failed, or its worker
        gone): cancelled, not re-issued, and not a failure of its pairing. Its last error
        reads NOT_NEEDED (why)."""
        reason = f"{NOT_NEEDED} ({why})"
        cur = self.conn.execute(
            "UPDATE jobs SET state = 'cancelled', worker = NULL, lease_expires = NULL,"
            " token = NULL, last_error = ?, updated = ?"
            " WHERE job_id = ? AND attempt = ? AND state = 'leased'",
            (reason, now, job.job_id, job.attempt),
        )
        if cur.rowcount == 1:
            self.counts.move(job, JobState.CANCELLED)
        return cur.rowcount == 1

    def mark_done(self, job: JobRow, now: float) -> None:
        """A leased job whose result the store folded (in the same transaction)."""
        self.conn.execute(
            "UPDATE jobs SET state = 'done', lease_expires = NULL, token = NULL, updated = ?"
            " WHERE job_id = ?",
            (now, job.job_id),
        )
        self.counts.move(job, JobState.DONE)

    def reissue_count(self) -> int:
        """Games handed out again so far (a lease lost or a failed game), from the jobs
        table: a queued job, or one cancelled while queued, was re-queued once per attempt
        it had; any other (one cancelled while leased among them: its last attempt was
        played or stopped, never re-queued) once per attempt after its first."""
        row = self.conn.execute(
            "SELECT COALESCE(SUM(CASE WHEN state = 'queued' OR (state = 'cancelled'"
            " AND COALESCE(last_error, '') NOT LIKE ?) THEN attempt"
            " ELSE MAX(attempt - 1, 0) END), 0) FROM jobs",
            (f"{NOT_NEEDED}%",),
        ).fetchone()
        return int(row[0])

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

    def failed_attempts(self, cluster: str) -> dict[str, int]:
        """formation -> games of the cluster that were played and failed."""
        return {f: c for (cl, f), c in self.counts.failed_attempts.items() if cl == cluster}

    def flagged_pairings(self, cluster: str) -> dict[tuple[str, str], str]:
        """(formation, opponent) -> why: pairings whose games failed too often."""
        return dict(self.counts.flagged.get(cluster, {}))

    def next_opponent_index(self, cluster: str, formation: str) -> int:
        return self.counts.created_by_formation[(cluster, formation)]


_STATE_OF = {state.value: state for state in JobState}
"""A dict lookup: Enum's own call costs ten times more, and this is the hot path."""


def _job_row(r: tuple[Any, ...]) -> JobRow:
    return JobRow(
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], _STATE_OF[r[7]], r[8], r[9], r[10], r[11]
    )
