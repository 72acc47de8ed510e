"""The coordinator on the bus: Zenoh callbacks hand events to one state thread.

Callbacks never touch state: they put the query or sample on a queue. The state thread
takes a batch of events, applies them to the Engine inside one store transaction,
commits (durable), and only then replies: an Ack always follows a durable fold.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import MSGPACK, BusConfig, open_session
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.keys import Keys, worker_of_token
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.admission import final_refusal
from cornerfarm.coordinator.clock import SteadyClock
from cornerfarm.coordinator.dblock import sole_writer
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.oddwatch import META as ODD_META
from cornerfarm.coordinator.outbound import Outbound
from cornerfarm.coordinator.replies import payload_of, reply, reply_error
from cornerfarm.coordinator.selector_desk import Selector, SelectorDesk
from cornerfarm.coordinator.store import JobState, Store

log = logging.getLogger(__name__)

LONG_POLL_S = 1.0
"""A job request with nothing to hand out is held this long before an empty answer."""
TICK_S = 0.25
DIRTY_TICK_S = 0.01
PROGRESS_EVERY_S = 1.0
STARTUP_GRACE_S = 3.0
"""After a restart, jobs the previous run leased to workers that have not reappeared by
then are re-issued."""
FINISH_GRACE_S = 30.0
"""Once every cluster is finished, wait this long at most for leased games to report."""
FINISHED_LINGER_S = 2 * LONG_POLL_S + 3.0
"""After the end, keep answering "finished" this long so workers waiting for it hear it."""
MAX_BATCH = 512
WAKE = (Event.WAKE, None)
MAX_ALIVE = 4096
"""Liveliness tokens followed at most; more are refused (and counted)."""
MAX_RENEWAL_BYTES = 64 * 1024
"""A renewal of MAX_RENEWAL_JOBS jobs takes about 16 KiB; anything much larger is junk."""


@dataclass
class _Waiting:
    query: zenoh.Query
    request: messages.JobRequest
    deadline: float
    acks: list[messages.Ack]
    tried: bool = False


@dataclass
class CoordinatorOptions:
    serve: bool = False
    """Keep serving the table (and the Selector) after the campaign finished."""
    on_finished: Callable[[Engine], None] | None = None
    selector: Selector | None = None
    clock: Callable[[], float] = field(default_factory=SteadyClock)
    """Epoch seconds that never step (`coordinator/clock.py`): leases are durations."""


class CoordinatorNode(Outbound):
    """Runs one campaign on the bus until it is finished (or stopped)."""

    def __init__(
        self,
        campaign: Campaign,
        store: Store,
        bus: BusConfig,
        options: CoordinatorOptions | None = None,
    ) -> None:
        self.campaign = campaign
        self.store = store
        self.bus = bus
        self.options = options or CoordinatorOptions()
        self.keys = Keys(campaign.bus.prefix)
        self.engine = Engine(campaign, store)
        self.events: queue.SimpleQueue[tuple[Event, Any]] = queue.SimpleQueue()
        """A SimpleQueue: `stop` puts on it from a signal handler, which a Queue's lock,
        held by the thread the handler interrupts, would hang."""
        self.stop_event = threading.Event()
        self.alive = self.engine.alive
        """Workers whose liveliness token is up: the engine keeps their records."""
        self.waiting: list[_Waiting] = []
        self.started = 0.0
        self.finished_at: float | None = None
        self.announced = False
        self.told_finished: set[str] = set()
        self.last_progress: list[tuple[str, dict[str, Any]]] = []
        self.batch_answers: dict[str, Any] = {}
        """Table and progress bodies of this batch of events (see `Outbound._once`)."""
        self.ready = threading.Event()
        self.desk: SelectorDesk | None = None

    # -- callbacks: hand on, nothing else ----------------------------------------------
    def _on_jobs(self, query: zenoh.Query) -> None:
        self.events.put((Event.JOBS, query))

    def _on_result(self, query: zenoh.Query) -> None:
        self.events.put((Event.RESULTS, query))

    def _on_renew(self, sample: zenoh.Sample) -> None:
        self.events.put((Event.RENEW, (str(sample.key_expr), sample.payload.to_bytes())))

    def _on_token(self, sample: zenoh.Sample) -> None:
        kind = Event.WORKER_UP if sample.kind == zenoh.SampleKind.PUT else Event.WORKER_DOWN
        self.events.put((kind, worker_of_token(str(sample.key_expr))))

    def _on_worker_state(self, sample: zenoh.Sample) -> None:
        self.events.put((Event.WORKER_STATE, (str(sample.key_expr), sample.payload.to_bytes())))

    def _on_table(self, query: zenoh.Query) -> None:
        self.events.put((Event.TABLE, query))

    def _on_progress_query(self, query: zenoh.Query) -> None:
        self.events.put((Event.PROGRESS, query))

    def _on_select(self, query: zenoh.Query) -> None:
        assert self.desk is not None  # declared only with it
        self.desk.submit(query)

    def stop(self) -> None:
        self.stop_event.set()
        self.events.put(WAKE)

    # -- main loop ---------------------------------------------------------------------
    def run(self) -> int:
        """Serve until finished (then exit 0), or until stop() is called."""
        with sole_writer(self.store.path, "starting another coordinator on it"):
            return self._run()

    def _run(self) -> int:
        now = self.options.clock()
        with self.store.transaction():
            # Leases held over from a previous run start a fresh term on this run's clock;
            # the startup grace re-issues those whose worker does not come back.
            self.engine.gate.pin_campaign(now)
            self.store.set_meta(ODD_META, json.dumps(dataclasses.asdict(self.campaign.odd_workers)))
            self.engine.resume_leases(now)
            self.engine.replan_all(now)
        with open_session(self.bus) as session:
            entities = [
                session.declare_queryable(self.keys.jobs("*"), self._on_jobs),
                session.declare_queryable(self.keys.results("*"), self._on_result),
                session.declare_subscriber(self.keys.renew("*"), self._on_renew),
                session.declare_subscriber(self.keys.worker_state("*"), self._on_worker_state),
                session.declare_queryable(self.keys.table, self._on_table),
                session.declare_queryable(self.keys.progress_all, self._on_progress_query),
                session.liveliness().declare_subscriber(
                    self.keys.worker_tokens, self._on_token, history=True
                ),
            ]
            if self.options.selector is not None:
                self.desk = SelectorDesk(
                    self.options.selector, self.keys.select, wake=lambda: self.events.put(WAKE)
                )
                entities.append(session.declare_queryable(self.keys.select, self._on_select))
            self.session = session
            # The grace counts from when workers' tokens can first be seen, not from a
            # start whose planning or connecting may itself take seconds.
            self.started = self.options.clock()
            done = self.store.counts_by_state().get(JobState.DONE, 0)
            log.info(
                "coordinator: campaign %s (%s) on %s, store %s",
                self.campaign.name,
                f"resumed, {done} games folded" if self.store.resumed else "new",
                ", ".join(self.bus.listen or self.bus.connect),
                self.store.path,
            )
            self.ready.set()
            ended = False
            try:
                self._loop(session)
                ended = True
            finally:
                # Held job requests: after the loop's last batch committed, their folds are
                # in the store, so their acks go now, with no jobs (a worker would send
                # those results again otherwise). After a failed batch, nothing is said.
                for waiting in self.waiting if ended else []:
                    try:
                        self._batch_reply(waiting.query, [], waiting.acks)()
                    except Exception:  # the rest of the shutdown goes on
                        log.exception("coordinator: a held request could not be answered")
                self.waiting = []
                for entity in entities:
                    entity.undeclare()
                if self.desk is not None:
                    self.desk.close()
                with self.store.transaction():  # the refusals counted, not yet written
                    late = self._selector_refusals(self.options.clock())
                    self.engine.housekeeping(self.options.clock(), final=True)
                for answer in late:
                    answer()
        return 0

    def _loop(self, session: zenoh.Session) -> None:
        last_progress = 0.0
        grace_done = False
        linger_until = 0.0
        last_expiry = 0.0
        while not self.stop_event.is_set():
            batch = self._next_batch()
            now = self.options.clock()
            self.batch_answers = {}
            replies: list[Callable[[], None]] = []
            with self.store.transaction():
                replies.extend(self._selector_refusals(now))
                for kind, payload in batch:
                    replies.extend(self._contained(kind, payload, now))
                self.engine.replan_dirty(now)
                if self.engine.housekeeping(now):  # once a minute: say how it goes
                    summary = progress.summary(self.engine, now, len(self.alive))
                    log.info("coordinator: %s", progress.summary_line(summary))
                if not grace_done and now - self.started >= STARTUP_GRACE_S:
                    grace_done = True
                    if self.engine.expire_leases(now, alive=set(self.alive)):
                        self.engine.replan_all(now)
                elif now - last_expiry >= TICK_S:
                    last_expiry = now
                    if self.engine.expire_leases(now):
                        self.engine.replan_all(now)
                replies.extend(self._serve_waiting(now))
            for answer in replies:  # the transaction is committed: now it is safe to answer
                answer()
            if now - last_progress >= PROGRESS_EVERY_S:
                last_progress = now
                self.engine.odd.refresh(self.store)
                self._publish_progress(session, now)
                self._publish_stops(session)
            if not self.announced and self._finished_and_drained(now):
                self.announced = True
                self._publish_progress(session, now)
                if self.options.on_finished is not None:
                    self.options.on_finished(self.engine)
                linger_until = now + FINISHED_LINGER_S
            if (
                self.announced
                and not self.options.serve
                and (now >= linger_until or self.alive <= self.told_finished)
            ):
                return

    def _next_batch(self) -> list[tuple[str, Any]]:
        # Clusters waiting for a deferred replan (engine.dirty) are looked at again soon.
        timeout = DIRTY_TICK_S if self.engine.replan_soon else TICK_S
        try:
            first = self.events.get(timeout=timeout)
        except queue.Empty:
            return []
        batch = [first]
        while len(batch) < MAX_BATCH:
            try:
                batch.append(self.events.get_nowait())
            except queue.Empty:
                break
        return batch

    def _selector_refusals(self, now: float) -> list[Callable[[], None]]:
        """Count the Selector's refusals; their error replies go once that is committed."""
        answers: list[Callable[[], None]] = []
        for refusal in self.desk.take_refusals() if self.desk is not None else ():
            self.engine.reject(Event.SELECT, refusal.reason, now)
            answers.append(functools.partial(reply_error, refusal.query, refusal.answer))
        return answers

    def _finished_and_drained(self, now: float) -> bool:
        """Every cluster finished, and the games still leased reported (or grace over)."""
        if not self.engine.finished:
            return False
        if self.finished_at is None:
            self.finished_at = now
            log.info("coordinator: every cluster is finished")
        leased = self.store.counts_by_state().get(JobState.LEASED, 0)
        return leased == 0 or now - self.finished_at > FINISH_GRACE_S

    # -- applying events ---------------------------------------------------------------
    def _contained(self, kind: Event, payload: Any, now: float) -> list[Callable[[], None]]:
        """Apply one event in its own savepoint. Whatever goes wrong while handling it
        undoes that event's writes alone, is counted as a rejection with its reason, and
        answers the asker with an error; the loop and the other events go on."""
        try:
            if kind.own_savepoints:
                return self._apply(kind, payload, now)
            with self.store.savepoint():
                return self._apply(kind, payload, now)
        except Exception as exc:  # one message must never end the coordinator
            log.exception("coordinator: could not handle a %s event", kind)
            reason = f"could not be handled: {type(exc).__name__}: {exc}"[:500]
            self.engine.reject(kind, reason, now)
            if kind.is_query:
                return [lambda: reply_error(payload, f"rejected: {reason}")]
            return []

    def _apply(self, kind: Event, payload: Any, now: float) -> list[Callable[[], None]]:
        if kind == Event.JOBS:
            return self._job_request(payload, now)
        if kind == Event.RESULTS:
            return self._result(payload, now)
        if kind == Event.RENEW:
            key, body = payload
            if len(body) > MAX_RENEWAL_BYTES:  # refused before decoding: it costs nothing
                self.engine.reject(
                    Event.RENEW, f"renewal of {len(body)} bytes (at most {MAX_RENEWAL_BYTES})", now
                )
                return []
            try:
                renewal = messages.decode(body, messages.LeaseRenewal)
            except DecodeError as exc:
                self.engine.reject(Event.RENEW, str(exc), now)
                return []
            if renewal.worker != worker_of_token(key):
                self.engine.reject(Event.RENEW, f"{renewal.worker!r} renewed on {key}", now)
                return []
            self.engine.renew(renewal.worker, renewal.jobs, now)
            return []
        if kind == Event.WORKER_STATE:
            key, body = payload
            try:
                status = messages.decode_status(body)
            except DecodeError as exc:
                self.engine.reject(Event.WORKER_STATE, str(exc), now)
                return []
            if status.worker != key.rsplit("/", 1)[-1]:
                self.engine.reject(Event.WORKER_STATE, f"{status.worker!r} published on {key}", now)
                return []
            self.engine.note_worker_state(status, now)
            return []
        if kind == Event.WORKER_UP:
            if payload not in self.alive and len(self.alive) >= MAX_ALIVE:
                self.engine.reject(Event.WORKER_UP, f"{payload!r}: {MAX_ALIVE} workers are up", now)
                return []
            self.alive.add(payload)
            log.info("coordinator: worker %s is up", payload)
            return []
        if kind == Event.WORKER_DOWN:
            self.alive.discard(payload)
            self.waiting = [w for w in self.waiting if w.request.worker != payload]
            if self.engine.worker_lost(payload, now):
                self.engine.replan_all(now)
            return []
        if kind == Event.TABLE:
            return [self._table_reply(payload)]
        if kind == Event.PROGRESS:
            return [self._progress_reply(payload, now)]
        return []

    def _job_request(self, query: zenoh.Query, now: float) -> list[Callable[[], None]]:
        try:
            request = messages.decode(payload_of(query), messages.JobRequest)
        except DecodeError as exc:
            return self._refuse(query, Event.JOBS, exc, now)
        asked_on = str(query.key_expr)
        if request.worker != worker_of_token(asked_on):  # a worker asks under its own key
            return self._refuse(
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

    def _serve_waiting(self, now: float) -> list[Callable[[], None]]:
        replies = []
        still = []
        queued = self.store.queued_count() if self.waiting else 0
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

    def _result(self, query: zenoh.Query, now: float) -> list[Callable[[], None]]:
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

    def _refuse(
        self, query: zenoh.Query, key: Event, exc: DecodeError, now: float
    ) -> list[Callable[[], None]]:
        """Count an undecodable query as rejected; its error reply says why."""
        self.engine.reject(key, str(exc), now)
        reason = f"rejected: {exc}"
        return [lambda: reply_error(query, reason)]
