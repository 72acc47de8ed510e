"""Results as they come: each folded exactly once, or refused with why.

The engine holds one ResultDesk. A result must be the lease holder's, for the attempt in
force, with the lease's token, possible counts, and played with what the campaign pins;
a game that did not count is retried, given up at the retry limit, or cancelled when
nobody needs it any more. Inside the caller's transaction, like every step of the engine.
"""

from __future__ import annotations

import hmac
import logging
from collections.abc import Callable

from cornerfarm.common.campaign.backends import spec_of
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.messages import NO_TOKEN, Ack, AckStatus, Result, ack_of
from cornerfarm.coordinator.admission import Refusal, checked_provenance, final_refusal
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.gate import Gate
from cornerfarm.coordinator.leases import LeaseBook
from cornerfarm.coordinator.oddwatch import OddWatch
from cornerfarm.coordinator.rates import FoldRate
from cornerfarm.coordinator.schema import JobRow, JobState
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.workers import WorkerBook

log = logging.getLogger("cornerfarm.coordinator.engine")


class ResultDesk:
    def __init__(
        self,
        campaign: Campaign,
        store: Store,
        gate: Gate,
        leases: LeaseBook,
        workers: WorkerBook,
        odd: OddWatch,
        *,
        reject: Callable[[Event, str, float], None],
        unwanted: Callable[[JobRow], bool],
        keep: Callable[[], set[str]],
        touched: Callable[[str], None],
    ) -> None:
        self.campaign = campaign
        self.store = store
        self.gate = gate
        self.leases = leases
        self.workers = workers
        self.odd = odd
        self.reject = reject
        """Counts a refused message (the engine's rejection log)."""
        self.unwanted = unwanted
        self.keep = keep
        self.touched = touched
        """Says a cluster has new results to plan from."""
        self.rate = FoldRate()

    def accept(self, result: Result, now: float) -> Ack:
        """Fold a result exactly once, or say why not. The caller commits, then acks."""
        job = self.store.jobs.job(result.job_id)

        def counted(reason: str) -> None:
            self.reject(
                Event.RESULTS, f"job {result.job_id} attempt {result.attempt}: {reason}", now
            )

        def refuse(reason: str, status: AckStatus = AckStatus.REJECTED) -> Ack:
            counted(reason)
            return ack_of(result.job_id, result.attempt, status, reason)

        if result.campaign != self.campaign.name:
            return refuse(f"campaign {result.campaign!r} is not {self.campaign.name!r}")
        if job is None:
            return refuse("unknown job")
        if job.state == JobState.DONE:
            return refuse("already folded", status=AckStatus.DUPLICATE)
        if result.worker in self.gate.excluded:
            return refuse(f"worker {result.worker} is excluded from this campaign")
        if result.attempt != job.attempt:
            return refuse(f"stale attempt (current attempt is {job.attempt})")
        if job.state == JobState.CANCELLED:  # e.g. a stopped result sent again
            return refuse("cancelled: nobody needs its game any more", AckStatus.CANCELLED)
        if job.state != JobState.LEASED:
            return refuse(f"job is {job.state}, not leased")
        if result.worker != job.worker:
            return refuse(f"job was leased to {job.worker}, not {result.worker}")
        if not _same_token(result.lease_token, job.token):  # the lease holder's alone
            return refuse("wrong lease token: not the result of the attempt handed out")
        pairing = (job.cluster, job.formation, job.opponent)
        if (result.cluster, result.formation, result.opponent) != pairing:
            return refuse("cluster, formation or opponent do not match the job")
        if not result.ok:  # a stopped game of a job still needed fails like any other
            return self._failed(job, result.reason or "game failed", now)
        success = self.campaign.situation_of(job.cluster).success
        checked = checked_provenance(
            result,
            self.campaign.games.corner_kicks,
            success,
            spec_of(self.campaign.backend).outcomes(success),
        )
        if isinstance(checked, Refusal):
            # The lease holder's own result for the attempt in force, and impossible: the
            # game counts as failed, so a pairing that always yields such results is
            # settled after retry_limit attempts instead of re-played forever.
            counted(checked.reason)
            return self._failed(job, f"result refused: {checked.reason}", now)
        try:
            played_otherwise = self.gate.programs(job, result, now)
        except ValueError as exc:  # pins that cannot be read: as impossible counts
            counted(str(exc))
            return self._failed(job, f"result refused: {exc}", now)
        if played_otherwise is not None:
            return self._wrong_programs(job, result.worker, played_otherwise, now)
        self.store.fold(job, result.n, result.k, result.outcomes, result.worker, checked, now)
        self.odd.note_fold(job.cluster)
        self.rate.add(now, result.n)
        self.workers.note(result.worker, now, self.keep)
        self.workers.note_fold(result.worker, result.n, now)
        self.touched(job.cluster)
        return Ack(result.job_id, result.attempt, AckStatus.FOLDED)

    def undecodable(self, entry: object, reason: str, now: float) -> Ack | None:
        """A result entry that did not decode: counted as a failed attempt when it names
        the attempt in force of a job leased to the worker it names, with that attempt's
        token (so that a worker whose results never decode cannot keep a pairing alive,
        and nobody else can fail its game), and answered with a final ack either way
        when it names a job and attempt an ack can carry."""
        final = final_refusal(entry, reason)
        if final is None:
            return None
        job = self.store.jobs.job(final.job_id)
        worker = entry.get("worker") if isinstance(entry, dict) else None
        token = entry.get("lease_token") if isinstance(entry, dict) else None
        if (
            job is not None
            and job.state == JobState.LEASED
            and job.attempt == final.attempt
            and job.worker == worker
            and _same_token(token, job.token)
        ):
            return self._failed(job, f"result refused: {reason}", now)
        return final

    def _wrong_programs(self, job: JobRow, worker: str, reason: str, now: float) -> Ack:
        """A game played with other programs than the campaign pins: not folded and not a
        failure of its pairing; the job goes to another worker, and this one gets no more."""
        self.reject(Event.RESULTS, f"job {job.job_id} attempt {job.attempt}: {reason}", now)
        self.leases.release(job, f"played by {worker} with other programs than pinned", now)
        self.gate.shut(worker, reason)
        self.touched(job.cluster)
        log.warning(
            "coordinator: worker %s played job %s with other programs than the campaign "
            "pins (%s); the job is handed out again and %s gets no more games",
            worker,
            job.job_id,
            reason,
            worker,
        )
        return ack_of(job.job_id, job.attempt, AckStatus.WRONG_PROGRAMS, reason)

    def _failed(self, job: JobRow, reason: str, now: float) -> Ack:
        """A game that did not count: cancelled if nobody needs it any more (stopped, or
        failed after its formation retired), else retried, or given up at the limit."""
        if self.unwanted(job):
            self.store.jobs.cancel_leased(job, reason, now)
            return ack_of(job.job_id, job.attempt, AckStatus.CANCELLED, reason)
        if job.failures + 1 >= self.campaign.games.retry_limit:
            self.store.jobs.give_up(job, reason, now)
            self.store.jobs.cancel_queued(job.cluster, now, pairing=(job.formation, job.opponent))
            log.error(
                "coordinator: job %s failed %d times (%s); pairing %s/%s/%s flagged",
                job.job_id,
                job.failures + 1,
                reason,
                job.cluster,
                job.formation,
                job.opponent,
            )
            self.touched(job.cluster)
            return ack_of(job.job_id, job.attempt, AckStatus.FAILED, reason)
        self.leases.retry(job, reason, now)
        log.warning(
            "coordinator: job %s attempt %d failed (%s); retrying", job.job_id, job.attempt, reason
        )
        return ack_of(job.job_id, job.attempt, AckStatus.RETRY, reason)

    def games_per_hour(self, now: float) -> float:
        return self.rate.per_hour(now)[0]


def _same_token(given: object, leased: str | None) -> bool:
    """Whether `given` is the leased attempt's token (compared in constant time); NO_TOKEN,
    what a result without one carries, is nobody's."""
    if not isinstance(given, str) or leased in (None, NO_TOKEN) or len(given) != len(leased):
        return False
    return hmac.compare_digest(given.encode(), leased.encode())
