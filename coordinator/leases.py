"""Handing out games and taking them back: leases, renewals, expiry, and the games nobody
needs any more (their formation retired, their cluster decided).

`Engine` is a Leases: these steps run on its store and campaign, inside the caller's
transaction, like every step of the engine.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from cornerfarm.common.campaign.jobs import job_for
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.messages import MAX_RENEWAL_JOBS, NO_TOKEN, Job
from cornerfarm.common.stats.association import Association, FormationState
from cornerfarm.common.stats.planner import ClusterPlan
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.gate import Gate
from cornerfarm.coordinator.store import JobRow, JobState, Store
from cornerfarm.coordinator.workers import WorkerBook

log = logging.getLogger("cornerfarm.coordinator.engine")


class Leases:
    """The lease steps of the engine (a mixin of `Engine`, which holds the state)."""

    campaign: Campaign
    store: Store
    workers: WorkerBook
    plans: dict[str, ClusterPlan]
    associations: dict[str, Association]
    dirty: set[str]
    reissued: int
    held_over: set[tuple[str, int]]
    """(job_id, attempt) of the leases a previous run left: the startup grace's concern."""
    reject: Callable[[str, str, float], None]
    new_token: Callable[[], str]
    gate: Gate
    _unforgettable: Callable[[], set[str]]

    # -- handing out jobs ------------------------------------------------------------
    def lease_jobs(self, worker: str, slots: int, backends: list[str], now: float) -> list[Job]:
        """Up to `slots` queued jobs for `worker`, oldest first, each a new attempt."""
        record = self.workers.note(worker, now, self._unforgettable)
        if record is None:
            self.reject(Event.JOBS, f"worker {worker!r}: {self.workers.cap} workers are known", now)
            return []
        if self.campaign.backend not in backends or slots <= 0:
            return []
        record.asked = max(record.asked, slots)  # what a worker of this backend asks for
        lease_s = self.campaign.bus.job_lease_s
        jobs: list[Job] = []
        for row in self.store.queued(slots):
            leased = self.store.lease(row, worker, now + lease_s, now, self.new_token())
            jobs.append(self.job_message(leased))
        if len(jobs) < slots:  # the queue ran short: the planner may want more games queued
            self.dirty.update(c for c in self.campaign.clusters if c not in self.associations)
        return jobs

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
        mine = {(j.job_id, j.attempt) for j in self.store.leased_to(worker)}
        if mine:
            self.workers.note(worker, now, self._unforgettable)
        expires = now + self.campaign.bus.job_lease_s
        return sum(
            self.store.renew(job_id, attempt, worker, expires)
            for job_id, attempt in mine.intersection(jobs)
        )

    def resume_leases(self, now: float) -> int:
        """Give the leases a previous run left a full term from `now` (its clock is not
        this run's: see `coordinator/clock.py`), and remember them (`held_over`); those of
        a worker excluded since go back at once."""
        for job in self.store.jobs(JobState.LEASED):
            if job.worker in self.gate.excluded:
                self._release(job, f"worker {job.worker} was excluded", now)
        self.held_over = {(j.job_id, j.attempt) for j in self.store.jobs(JobState.LEASED)}
        return self.store.extend_leases(now + self.campaign.bus.job_lease_s)

    def worker_lost(self, worker: str, now: float) -> list[str]:
        """Re-issue every job leased to a worker whose liveliness token went away."""
        leased = self.store.leased_to(worker)
        for job in leased:
            self._release(job, f"worker {worker} went away", now)
        lost = [j.job_id for j in leased]
        self.workers.forget(worker)
        if lost:
            log.warning("coordinator: worker %s went away; its jobs %s re-issued or, if "
                        "nobody needs them, cancelled", worker, lost)  # fmt: skip
        return lost

    def expire_leases(self, now: float, alive: set[str] | None = None) -> list[str]:
        """Re-issue leased jobs whose lease ran out; with `alive` (the startup grace), also
        those held over from the previous run whose worker has not come back. A lease of
        this run stands until it runs out or its worker's token goes: a worker whose token
        reaches the coordinator after its first job request keeps its games."""
        expired = []
        for job in self.store.jobs(JobState.LEASED):
            held_over = (job.job_id, job.attempt) in self.held_over
            gone = alive is not None and held_over and job.worker not in alive
            if gone or (job.lease_expires is not None and job.lease_expires < now):
                self._release(job, "lease expired", now)
                expired.append(job.job_id)
        if expired:
            log.warning("coordinator: leases expired: %s re-issued or, if nobody needs "
                        "them, cancelled", expired)  # fmt: skip
        return expired

    def unwanted(self, job: JobRow) -> bool:
        """Nobody needs this job's game any more: its cluster is associated, or its
        formation is retired there. With per-team validation every game of a pairing
        counts towards its team's own check, so then every game is still needed."""
        if self.campaign.per_team:
            return False
        if job.cluster in self.associations:
            return True
        plan = self.plans.get(job.cluster)
        return plan is not None and any(
            s.formation == job.formation and s.status == FormationState.RETIRED
            for s in plan.formations
        )

    def games_to_stop(self) -> list[tuple[str, int]]:
        """(job_id, attempt) of the leased games nobody needs any more: what StopGames
        names, so that the workers playing them stop instead of finishing them."""
        if self.campaign.per_team:
            return []
        stop = [(j.job_id, j.attempt) for j in self.store.jobs(JobState.LEASED) if self.unwanted(j)]
        return stop[:MAX_RENEWAL_JOBS]

    def _release(self, job: JobRow, why: str, now: float) -> None:
        """A leased job whose lease is gone: re-issued, or cancelled if nobody needs it."""
        if self.unwanted(job):
            self.store.cancel_leased(job, why, now)
        else:
            self.store.requeue(job.job_id, now, error=why)
            self.reissued += 1
