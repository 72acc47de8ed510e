"""Handing out games and taking them back: leases, renewals, expiry, re-issues.

The engine holds one LeaseBook. It owns what only leases concern: the leases a previous
run left (`held_over`) and the count of games handed out again (`reissued`); it is told
by the engine, through `unwanted`, which games nobody needs any more (their formation
retired, their cluster decided). Its steps run on the store inside the caller's
transaction, like every step of the engine.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from cornerfarm.common.campaign.jobs import job_for
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.messages import MAX_RENEWAL_JOBS, NO_TOKEN, Job
from cornerfarm.coordinator.gate import Gate
from cornerfarm.coordinator.schema import JobRow, JobState
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.workers import WorkerBook

log = logging.getLogger("cornerfarm.coordinator.engine")


class LeaseBook:
    """The campaign's leases, over its store's jobs."""

    def __init__(
        self,
        campaign: Campaign,
        store: Store,
        workers: WorkerBook,
        gate: Gate,
        *,
        new_token: Callable[[], str],
        unwanted: Callable[[JobRow], bool],
        keep: Callable[[], set[str]],
    ) -> None:
        self.campaign = campaign
        self.store = store
        self.workers = workers
        self.gate = gate
        self.new_token = new_token
        """Each leased attempt's secret (`messages.LeaseToken`)."""
        self.unwanted = unwanted
        """Whether nobody needs a job's game any more (the engine knows)."""
        self.keep = keep
        """Workers whose records may not be forgotten (`WorkerBook.note`)."""
        self.reissued = store.jobs.reissue_count()
        """Games handed out again (a lease lost or a failed game), counted on from what the
        database says (restarts included)."""
        self.held_over: set[tuple[str, int]] = set()
        """(job_id, attempt) of the leases a previous run left: the startup grace's concern."""

    # -- handing out jobs ------------------------------------------------------------
    def lease(self, worker: str, slots: int, now: float) -> list[Job] | None:
        """Up to `slots` queued jobs for `worker`, oldest first, each a new attempt; None
        when the worker cannot be noted (the book is full of workers that must stay)."""
        record = self.workers.note(worker, now, self.keep)
        if record is None:
            return None
        record.asked = max(record.asked, slots)  # what a worker of this backend asks for
        lease_s = self.campaign.bus.job_lease_s
        return [
            self.job_message(
                self.store.jobs.lease(row, worker, now + lease_s, now, self.new_token())
            )
            for row in self.store.jobs.queued(slots)
        ]

    def job_message(self, row: JobRow) -> Job:
        return job_for(
            self.campaign,
            row.job_id,
            row.attempt,
            row.cluster,
            row.formation,
            row.opponent,
            row.seed,
            row.token or NO_TOKEN,
        )

    def renew(self, worker: str, jobs: list[tuple[str, int]], now: float) -> int:
        """Extend the leases a worker says it is still playing; only its own count.

        Costs at most the worker's own leases, whatever the message holds (the wire caps
        a renewal at MAX_RENEWAL_JOBS entries)."""
        mine = {(j.job_id, j.attempt) for j in self.store.jobs.leased_to(worker)}
        if mine:
            self.workers.note(worker, now, self.keep)
        expires = now + self.campaign.bus.job_lease_s
        return sum(
            self.store.jobs.renew(job_id, attempt, worker, expires)
            for job_id, attempt in mine.intersection(jobs)
        )

    def resume(self, now: float) -> int:
        """Give the leases a previous run left a full term from `now` (its clock is not
        this run's: see `coordinator/clock.py`), and remember them (`held_over`); those of
        a worker excluded since go back at once."""
        for job in self.store.jobs.rows(JobState.LEASED):
            if job.worker in self.gate.excluded:
                self.release(job, f"worker {job.worker} was excluded", now)
        self.held_over = {(j.job_id, j.attempt) for j in self.store.jobs.rows(JobState.LEASED)}
        return self.store.jobs.extend_leases(now + self.campaign.bus.job_lease_s)

    def worker_lost(self, worker: str, now: float) -> list[str]:
        """Re-issue every job leased to a worker whose liveliness token went away."""
        leased = self.store.jobs.leased_to(worker)
        for job in leased:
            self.release(job, f"worker {worker} went away", now)
        lost = [j.job_id for j in leased]
        self.workers.forget(worker)
        if lost:
            log.warning("coordinator: worker %s went away; its jobs %s re-issued or, if "
                        "nobody needs them, cancelled", worker, lost)  # fmt: skip
        return lost

    def expire(self, now: float, alive: set[str] | None = None) -> list[str]:
        """Re-issue leased jobs whose lease ran out; with `alive` (the startup grace), also
        those held over from the previous run whose worker has not come back. A lease of
        this run stands until it runs out or its worker's token goes: a worker whose token
        reaches the coordinator after its first job request keeps its games."""
        expired = []
        for job in self.store.jobs.rows(JobState.LEASED):
            held_over = (job.job_id, job.attempt) in self.held_over
            gone = alive is not None and held_over and job.worker not in alive
            if gone or (job.lease_expires is not None and job.lease_expires < now):
                self.release(job, "lease expired", now)
                expired.append(job.job_id)
        if expired:
            log.warning("coordinator: leases expired: %s re-issued or, if nobody needs "
                        "them, cancelled", expired)  # fmt: skip
        return expired

    def to_stop(self) -> list[tuple[str, int]]:
        """(job_id, attempt) of the leased games nobody needs any more: what StopGames
        names, so that the workers playing them stop instead of finishing them."""
        if self.campaign.per_team:
            return []
        leased = self.store.jobs.rows(JobState.LEASED)
        return [(j.job_id, j.attempt) for j in leased if self.unwanted(j)][:MAX_RENEWAL_JOBS]

    def release(self, job: JobRow, why: str, now: float) -> None:
        """A leased job whose lease is gone: re-issued, or cancelled if nobody needs it."""
        if self.unwanted(job):
            self.store.jobs.cancel_leased(job, why, now)
        else:
            self.store.jobs.requeue(job.job_id, now, error=why)
            self.reissued += 1

    def retry(self, job: JobRow, reason: str, now: float) -> None:
        """A failed game's job, queued again as a new attempt."""
        self.store.jobs.retry(job, reason, now)
        self.reissued += 1
