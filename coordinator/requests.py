"""Job requests and results, as the coordinator's state thread handles them.

A job request carries results and asks for jobs: its results are folded now, its jobs
leased once the batch's folds are planned, and a request with nothing to hand out is held
(a long poll) until a job is queued or its time is up. A result alone is folded and
answered. The node holds one RequestDesk; its answers leave once the batch is committed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import MSGPACK
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.keys import Keys, worker_of_token
from cornerfarm.coordinator.admission import final_refusal
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.replies import payload_of, reply, reply_error
from cornerfarm.coordinator.store import Store

log = logging.getLogger("cornerfarm.coordinator.node")

LONG_POLL_S = 1.0
"""A job request with nothing to hand out is held this long before an empty answer."""


@dataclass
class _Waiting:
    query: zenoh.Query
    request: messages.JobRequest
    deadline: float
    acks: list[messages.Ack]
    tried: bool = False


class RequestDesk:
    def __init__(self, engine: Engine, store: Store, keys: Keys, alive: set[str]) -> None:
        self.engine = engine
        self.store = store
        self.keys = keys
        self.alive = alive
        """Workers whose liveliness token is up (the node's)."""
        self.waiting: list[_Waiting] = []
        self.told_finished: set[str] = set()
        """Workers answered that the campaign is finished (bounded like `alive`)."""

    def forget(self, worker: str) -> None:
        """A worker gone: its held requests are not answered."""
        self.waiting = [w for w in self.waiting if w.request.worker != worker]

    def answer_held(self, ended: bool) -> None:
        """At the stop: after the loop's last batch committed, the held requests' folds are
        in the store, so their acks go now, with no jobs (a worker would send those
        results again otherwise). After a failed batch, nothing is said."""
        for waiting in self.waiting if ended else []:
            try:
                self._batch_reply(waiting.query, [], waiting.acks)()
            except Exception:  # the rest of the shutdown goes on
                log.exception("coordinator: a held request could not be answered")
        self.waiting = []

    def job_request(self, query: zenoh.Query, now: float) -> list[Callable[[], None]]:
        try:
            request = messages.decode(payload_of(query), messages.JobRequest)
        except DecodeError as exc:
            return self.refuse(query, Event.JOBS, exc, now)
        asked_on = str(query.key_expr)
        if request.worker != worker_of_token(asked_on):  # a worker asks under its own key
            return self.refuse(
                query, Event.JOBS, DecodeError(f"{request.worker!r} asked on {asked_on}"), now
            )
        acks = []
        for entry in request.results:
            try:
                result = messages.result_from_dict(entry)
            except DecodeError as exc:
                reason = f"result inside a job request: {exc}"
                self.engine.reject(Event.JOBS, reason, now)
                final = self._undecodable(entry, reason, now)
                if final is not None:  # so that its spool forgets it
                    acks.append(final)
                continue
            acks.append(self._accept(result, now))
        # Jobs are leased in _serve_waiting, after this batch's folds are planned.
        self.waiting.append(_Waiting(query, request, now + LONG_POLL_S, acks))
        return []

    def serve_waiting(self, now: float) -> list[Callable[[], None]]:
        replies = []
        still = []
        queued = self.store.jobs.queued_count() if self.waiting else 0
        for waiting in self.waiting:
            r = waiting.request
            if self.engine.finished:
                if r.worker in self.alive:  # bounded like `alive`
                    self.told_finished.add(r.worker)
                replies.append(self._batch_reply(waiting.query, [], waiting.acks, finished=True))
                continue
            refusal = self.engine.gate.refusal(r.worker)
            if refusal:  # it is told, and stops; its acks still go
                self.engine.reject(Event.JOBS, f"job request of {r.worker}: {refusal}", now)
                replies.append(self._batch_reply(waiting.query, [], waiting.acks, refusal=refusal))
                continue
            # A request that found the queue empty is tried again only once it is not.
            jobs = []
            if not waiting.tried or queued > 0:
                waiting.tried = True
                try:  # like every event: what goes wrong undoes this request's leases alone
                    with self.store.savepoint():
                        jobs = self.engine.lease_jobs(r.worker, r.slots, r.backends, now)
                except Exception as exc:  # no jobs then, but the acks of its folds still go
                    log.exception("coordinator: could not lease jobs to %s", r.worker)
                    reason = f"could not be handled: {type(exc).__name__}: {exc}"[:500]
                    self.engine.reject(Event.JOBS, reason, now)
                    replies.append(self._batch_reply(waiting.query, [], waiting.acks))
                    continue
                queued = max(0, queued - len(jobs))
            if jobs or r.slots <= 0 or not r.hold or now >= waiting.deadline:
                replies.append(self._batch_reply(waiting.query, jobs, waiting.acks))
            else:
                still.append(waiting)
        self.waiting = still
        return replies

    def _batch_reply(
        self,
        query: zenoh.Query,
        jobs: list[messages.Job],
        acks: list[messages.Ack],
        finished: bool = False,
        refusal: str = "",
    ) -> Callable[[], None]:
        body = messages.encode(
            messages.JobBatch(
                jobs=[messages.job_to_dict(j) for j in jobs],
                finished=finished,
                acks=[messages.to_dict(a) for a in acks],
                refusal=messages.cut(refusal),
            )
        )
        key = str(query.key_expr)
        return lambda: reply(query, key, body, MSGPACK)

    def result(self, query: zenoh.Query, now: float) -> list[Callable[[], None]]:
        data, key = payload_of(query), str(query.key_expr)
        try:
            result = messages.decode(data, messages.Result)
        except DecodeError as exc:
            reason = f"rejected: {exc}"
            self.engine.reject(Event.RESULTS, str(exc), now)
            final = self._undecodable(messages.peek(data), reason, now)
            if final is None:
                return [lambda: reply_error(query, reason)]
            body = messages.encode(final)
            return [lambda: reply(query, key, body, MSGPACK)]
        ack = self._accept(result, now)
        body = messages.encode(ack)
        return [lambda: reply(query, key, body, MSGPACK)]

    def _accept(self, result: messages.Result, now: float) -> messages.Ack:
        """Fold one result in its own savepoint; one that cannot be folded is refused with
        a final REJECTED ack (the worker drops it from its spool), never retried forever."""
        try:
            with self.store.savepoint():
                return self.engine.accept_result(result, now)
        except Exception as exc:  # the store refused it: undo it alone, say why
            log.exception("coordinator: could not fold %s", result.job_id)
            reason = f"could not be folded: {type(exc).__name__}: {exc}"[:500]
            self.engine.reject(Event.RESULTS, f"job {result.job_id}: {reason}", now)
            return messages.ack_of(
                result.job_id, result.attempt, messages.AckStatus.REJECTED, reason
            )

    def _undecodable(self, entry: object, reason: str, now: float) -> messages.Ack | None:
        """A result that did not decode, its game failed in its own savepoint (as `_accept`
        folds one); if the store refuses that, the attempt is left to its lease, and the
        final ack still goes, so that the worker's spool forgets the result."""
        try:
            with self.store.savepoint():
                return self.engine.undecodable_result(entry, reason, now)
        except Exception as exc:
            log.exception("coordinator: could not fail the game of an undecodable result")
            self.engine.reject(Event.RESULTS, f"could not be handled: {exc}"[:500], now)
            return final_refusal(entry, reason)

    def refuse(
        self, query: zenoh.Query, key: Event, exc: DecodeError, now: float
    ) -> list[Callable[[], None]]:
        """Count an undecodable query as rejected; its error reply says why."""
        self.engine.reject(key, str(exc), now)
        reason = f"rejected: {exc}"
        return [lambda: reply_error(query, reason)]
