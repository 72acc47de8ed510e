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
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.keys import Keys, worker_of_token
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.clock import SteadyClock
from cornerfarm.coordinator.dblock import sole_writer
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.oddwatch import META as ODD_META
from cornerfarm.coordinator.outbound import Outbound
from cornerfarm.coordinator.replies import reply_error
from cornerfarm.coordinator.requests import LONG_POLL_S, RequestDesk
from cornerfarm.coordinator.selector_desk import Selector, SelectorDesk
from cornerfarm.coordinator.store import JobState, Store

log = logging.getLogger(__name__)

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
class CoordinatorOptions:
    serve: bool = False
    """Keep serving the table (and the Selector) after the campaign finished."""
    on_finished: Callable[[Engine], None] | None = None
    selector: Selector | None = None
    clock: Callable[[], float] = field(default_factory=SteadyClock)
    """Epoch seconds that never step (`coordinator/clock.py`): leases are durations."""


class CoordinatorNode:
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
        self.started = 0.0
        self.finished_at: float | None = None
        self.announced = False
        self.requests = RequestDesk(self.engine, store, self.keys, self.alive)
        """Job requests (held until a job is queued) and results."""
        self.outbound = Outbound(campaign, store, self.engine, self.keys)
        """What it puts and answers: progress, the table, stops."""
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
            done = self.store.jobs.counts_by_state().get(JobState.DONE, 0)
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
                self.requests.answer_held(ended)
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
            self.outbound.answers.clear()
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
                replies.extend(self.requests.serve_waiting(now))
            for answer in replies:  # the transaction is committed: now it is safe to answer
                answer()
            if now - last_progress >= PROGRESS_EVERY_S:
                last_progress = now
                self.engine.odd.refresh(self.store)
                self.outbound.publish_progress(session, now)
                self.outbound.publish_stops(session)
            if not self.announced and self._finished_and_drained(now):
                self.announced = True
                self.outbound.publish_progress(session, now)
                if self.options.on_finished is not None:
                    self.options.on_finished(self.engine)
                linger_until = now + FINISHED_LINGER_S
            if (
                self.announced
                and not self.options.serve
                and (now >= linger_until or self.alive <= self.requests.told_finished)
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
        leased = self.store.jobs.counts_by_state().get(JobState.LEASED, 0)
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
            return self.requests.job_request(payload, now)
        if kind == Event.RESULTS:
            return self.requests.result(payload, now)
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
            self.requests.forget(payload)
            if self.engine.worker_lost(payload, now):
                self.engine.replan_all(now)
            return []
        if kind == Event.TABLE:
            return [self.outbound.table_reply(payload)]
        if kind == Event.PROGRESS:
            return [self.outbound.progress_reply(payload, now)]
        return []
