"""The worker on the bus: pulls jobs for its free slots, runs them, delivers results.

One thread runs the worker, on one queue of events; each slot is a process of its own
(worker/slot.py) read by a small thread that only hands its answers on, and Zenoh's
replies arrive on that queue too, so games go on while a round trip is in flight. A
result is spooled to disk before it is sent and forgotten only when the coordinator
acks it. SIGTERM drains (no new jobs, leased games finish and are delivered, then
exit); a second SIGTERM or Ctrl-C stops at once, and the leases of the unfinished
games run out on the coordinator.
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
import socket
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import BusConfig, reply_payload
from cornerfarm.common.campaign.model import Backend, Campaign
from cornerfarm.common.errors import DecodeError, InvalidInputError
from cornerfarm.common.keys import Keys
from cornerfarm.common.messages import WorkerState
from cornerfarm.common.situations import PLURALS
from cornerfarm.worker.answers import note_ack, result_of_answer
from cornerfarm.worker.events import WorkerEvent
from cornerfarm.worker.exchange import Exchange, decoded_entries, fitting, refusal_of
from cornerfarm.worker.heartbeat import Heartbeat
from cornerfarm.worker.lifecycle import Lifecycle
from cornerfarm.worker.pace import Pace
from cornerfarm.worker.slot_pool import SlotAnswer, SlotPool
from cornerfarm.worker.spool import Spool
from cornerfarm.worker.stops import MAX_STOP_BYTES, StopOrders

log = logging.getLogger(__name__)
T = TypeVar("T")

MAX_EVENTS_PER_WAIT = 256
"""Events handled in a row before the loop feeds its slots and renews its leases again."""
MAX_STOPS_WAITING = 8
"""StopGames samples (up to 64 KiB each) queued at most; more are dropped until then."""
REQUEST_TIMEOUT_S = 10.0
"""How long a job request or a result delivery waits for the coordinator's answer."""
IDLE_RETRY_S = 1.0
"""Pause before asking again when the coordinator is unreachable."""
FINISHED_RETRY_S = 5.0


@dataclass
class WorkerOptions:
    worker_id: str = field(default_factory=lambda: f"{socket.gethostname()}-{os.getpid()}")
    slots: int = 1
    backends: tuple[Backend, ...] = (Backend.SYNTHETIC,)
    spool_path: Path | None = None
    workdir: Path | None = None
    exit_when_done: bool = False
    """Exit once the coordinator says its campaign is finished (demos and tests)."""
    max_jobs: int | None = None
    """Stop asking after this many jobs (benchmarks)."""
    campaign: Campaign | None = None
    """`--campaign`: play only jobs that are games of this campaign as written here."""


class WorkerNode:
    """One worker process with `slots` game slots."""

    def __init__(self, bus: BusConfig, prefix: str, options: WorkerOptions) -> None:
        self.bus = bus
        self.keys = Keys(prefix)
        self.options = options
        self.id = options.worker_id
        try:  # the id is a key chunk and a field of every message: refuse a bad one now
            messages.check(messages.JobRequest(self.id, 0, []))
        except DecodeError as exc:
            raise InvalidInputError(
                f"worker id {self.id!r} cannot be used on the bus (1 to {messages.MAX_NAME} "
                f"characters, no '/', wildcard or whitespace): {exc}"
            ) from None
        root = Path(tempfile.gettempdir())
        self.spool_path = options.spool_path or root / f"cornerfarm-spool-{self.id}.db"
        self.spool = Spool(self.spool_path)
        self.workdir = options.workdir or root / f"cornerfarm-games-{self.id}"
        self.events: queue.SimpleQueue[tuple[WorkerEvent, Any]] = queue.SimpleQueue()
        """(kind, payload): see `worker/events.py`. A SimpleQueue, whose put is safe in a
        signal handler (a Queue's lock may be held by the very thread the handler
        interrupts, and the worker would hang)."""
        self.slots = SlotPool(self.events)
        self.stops = StopOrders()
        self.backlog: deque[messages.Job] = deque()
        """Jobs leased to this worker and not started yet (the prefetch)."""
        self.exchange: Exchange | None = None
        self.exchanges = 0
        self.next_exchange_at = 0.0
        self.starved = False
        """The last request for jobs came back empty: ask again only when a game ends."""
        self.coordinator_lost_at: float | None = None
        """When a round trip first went unanswered (None: the coordinator answers)."""
        self.pace = Pace()
        self.life = Lifecycle(self.id, wake=lambda: self.events.put((WorkerEvent.WAKE, None)))
        """Draining and stopping, on signals and on the coordinator's word."""
        self.stops_waiting = threading.BoundedSemaphore(MAX_STOPS_WAITING)
        """StopGames samples queued and not handled yet, at most MAX_STOPS_WAITING."""
        self.jobs_taken = 0
        self.misconfigured = False
        """A job was refused as not a game of this worker's --campaign: it drains."""
        self.shut_out: str | None = None
        """Why the coordinator takes no more games from this worker (its programs are not
        those the campaign pins, or it was excluded): it stops (`cornerfarm worker`
        exits with 7)."""
        self.state = WorkerState.STARTING
        self.host = socket.gethostname()
        self.heartbeat = Heartbeat(self.id, self.keys, self.host, options.slots)
        """What it says of itself: its state, and its lease renewals."""

    def install_signal_handlers(self) -> None:
        self.life.install()

    def _report_state(self, session: zenoh.Session, force: bool = False) -> None:
        draining = self.life.draining.is_set() and self.state != WorkerState.STOPPED
        state = WorkerState.DRAINING if draining else self.state
        self.heartbeat.report(
            session, state, self.running(), len(self.spool), self.jobs_taken, force=force
        )

    def running(self) -> int:
        return self.slots.running()

    def in_hand(self) -> int:
        """Jobs leased to this worker: playing, or waiting for a slot."""
        return self.running() + len(self.backlog)

    def _take_answer(self, event: SlotAnswer) -> messages.Result | None:
        """The result of the game a slot answered for (the caller spools it)."""
        played = self.slots.take(event)
        if played is None:
            return None
        job, started = played
        if job is None:  # an idle slot's process died: it was started again
            return None
        answer = event.answer
        if answer.get("ok"):
            self.pace.game(time.monotonic() - started)
        stopped = self.stops.was_stopped((job.job_id, job.attempt)) and not answer.get("ok")
        return result_of_answer(job, answer, self.id, self.host, started, stopped)

    # -- bus ---------------------------------------------------------------------------
    def _send_exchange(
        self, session: zenoh.Session, due: list[messages.Result], want: int, hold: bool
    ) -> None:
        """Start one round trip: deliver the `due` spooled results, ask for `want` jobs.

        The answer comes back as events (see `_on_reply`): the loop keeps feeding the
        slots from the backlog meanwhile, so games and round trips overlap.
        """
        due = fitting(due)
        request = messages.JobRequest(
            self.id,
            want,
            list(self.options.backends),
            results=[messages.to_dict(r) for r in due],
            hold=hold,
        )
        self.exchanges += 1
        exchange = Exchange(self.exchanges, time.monotonic(), due, want)
        self.exchange = exchange
        events = self.events

        def on_reply(reply: zenoh.Reply) -> None:  # on Zenoh's thread: hand on, nothing else
            events.put((WorkerEvent.REPLY, (exchange.token, reply_payload(reply))))

        def on_done() -> None:
            events.put((WorkerEvent.DONE, exchange.token))

        session.get(
            self.keys.jobs(self.id),
            payload=messages.encode(request),
            timeout=REQUEST_TIMEOUT_S,
            handler=zenoh.handlers.Callback(on_reply, on_done, indirect=False),
        )

    def _on_reply(self, token: int, body: bytes | None) -> None:
        exchange = self.exchange
        if exchange is None or token != exchange.token or body is None:
            return
        try:
            batch = messages.decode(body, messages.JobBatch)
        except DecodeError as exc:
            log.error("worker %s: bad job batch: %s", self.id, exc)
            return
        jobs = self._decoded(batch.jobs, messages.job_from_dict)
        # One result per (job, attempt) in a request (`exchange.fitting`), so an ack names one.
        carried = {(r.job_id, r.attempt): r for r in exchange.results}
        acks = []
        for ack in self._decoded(batch.acks, messages.ack_from_dict):
            if (ack.job_id, ack.attempt) in carried:  # an ack for any other is not ours to take
                acks.append(ack)
            else:
                log.error("worker %s: an ack for %s attempt %d, a result this request did not "
                          "carry, ignored", self.id, ack.job_id, ack.attempt)  # fmt: skip
        exchange.answered = True
        exchange.finished = exchange.finished or batch.finished
        held = [*self.backlog, *self.slots.jobs()]
        taken, not_taken = exchange.take(jobs, held)
        for job, why in not_taken:  # its lease runs out and re-issues it
            log.error("worker %s: %s attempt %d not taken: %s", self.id, job.job_id,
                      job.attempt, why)  # fmt: skip
        for job in taken:
            self.jobs_taken += 1
            refusal = refusal_of(job, self.options.backends, self.options.campaign)
            if refusal is None:
                self.backlog.append(job)
                continue
            refused, of_campaign = refusal
            log.error("worker %s: %s attempt %d not played: %s", self.id, job.job_id,
                      job.attempt, refused)  # fmt: skip
            self.spool.put_many([messages.result_of(
                job, ok=False, n=0, k=0, outcomes={}, worker=self.id,
                reason=f"not played: {refused}",
            )])  # fmt: skip
            if of_campaign and not self.misconfigured:
                # A file that is not the coordinator's would refuse game after game and
                # flag every pairing: stop taking games, say why, and exit with 1.
                self.misconfigured = True
                log.error("worker %s: stopping: its --campaign file is not the "
                          "coordinator's campaign; restart it with that file", self.id)  # fmt: skip
                self.life.draining.set()
        self.spool.ack_many([carried[(a.job_id, a.attempt)] for a in acks])
        for ack in acks:
            exchange.acked.add((ack.job_id, ack.attempt))
            shut_out = note_ack(self.id, ack, carried[(ack.job_id, ack.attempt)].campaign)
            if shut_out is not None:
                self._shut_out(shut_out)
        if batch.refusal:
            self._shut_out(f"the coordinator hands it no more games: {batch.refusal}")

    def _decoded(self, entries: list[Any], decode: Callable[[Any], T]) -> list[T]:
        """The entries of a batch that decode; a bad one is logged and skipped alone."""
        good, bad = decoded_entries(entries, decode)
        for problem in bad:
            log.error("worker %s: bad entry in a job batch: %s", self.id, problem)
        return good

    def _shut_out(self, why: str) -> None:
        """Stop at once: the games still running could not count either. Their leases
        go back when this worker's liveliness token does."""
        if self.shut_out is None:
            self.shut_out = why
            log.warning("worker %s: stopping: %s; fix this machine, then start it again",
                        self.id, why)  # fmt: skip
        self.life.stopping.set()

    def _on_exchange_done(self, token: int) -> None:
        """The round trip is over: back off what was not acked, learn from its timing."""
        exchange = self.exchange
        if exchange is None or token != exchange.token:
            return
        self.exchange = None
        now_wall, now = time.time(), time.monotonic()
        for result in exchange.results:
            if (result.job_id, result.attempt) not in exchange.acked:
                self.spool.backoff(result, now_wall)
        if not exchange.answered:
            if self.coordinator_lost_at is None:
                self.coordinator_lost_at = now
                log.warning("worker %s: the coordinator does not answer on %s; asking again "
                            "(%d results spooled, %d games in hand)", self.id,
                            self.keys.jobs(self.id), len(self.spool), self.in_hand())  # fmt: skip
            if exchange.wanted > 0:
                self.next_exchange_at = now + IDLE_RETRY_S
            return
        if self.coordinator_lost_at is not None:
            log.info("worker %s: the coordinator answers again, after %.0f s", self.id,
                     now - self.coordinator_lost_at)  # fmt: skip
            self.coordinator_lost_at = None
        self.pace.round_trip(now - exchange.sent)
        self.starved = exchange.wanted > 0 and exchange.jobs == 0
        if exchange.finished and self.in_hand() == 0:
            if self.options.exit_when_done:
                self.state = WorkerState.DONE
            else:
                self.next_exchange_at = now + FINISHED_RETRY_S

    def _want(self) -> tuple[int, bool]:
        """How many jobs to ask for, and whether the coordinator may hold the request.

        Free slots, plus a prefetch when games are short next to a round trip (Pace);
        with real-length games the prefetch is zero and a worker leases only what it
        plays. The request may be held (long poll) while nothing plays, or while games
        are long; with short games playing it is answered at once, so that their
        results do not wait behind a long poll.
        """
        if self.life.draining.is_set() or self.state == WorkerState.DONE:
            return 0, False
        prefetch, in_hand = self.pace.prefetch(), self.in_hand()
        target = self.options.slots * (1 + prefetch)
        if self.options.max_jobs is not None:
            target = min(target, self.options.max_jobs - self.jobs_taken + in_hand)
        want = max(0, target - in_hand)
        hold = in_hand == 0 or prefetch == 0
        if self.starved and not hold:  # asked for nothing in vain: again when a game ends
            return 0, False
        return want, hold

    # -- main loop ---------------------------------------------------------------------
    def run(self) -> int:
        self.slots.start(self.options.slots)
        try:
            session = self.life.connect(self.bus, self.running)
            if session is None:
                return 0
            with session:
                token = session.liveliness().declare_token(self.keys.worker_token(self.id))
                stops = session.declare_subscriber(self.keys.stop, self._on_stop)
                log.info(
                    "worker %s: connected to %s with %d slots (%s), %d results spooled",
                    self.id,
                    ", ".join(self.bus.connect),
                    self.options.slots,
                    ", ".join(self.options.backends),
                    len(self.spool),
                )
                self.state = WorkerState.RUNNING
                self._loop(session)
                self.state = WorkerState.STOPPED
                self._report_state(session, force=True)
                stops.undeclare()
                token.undeclare()
        finally:
            self.slots.stop()
            left = len(self.spool)
            self.spool.close()
            if left == 0 and self.options.spool_path is None:
                _remove_spool(self.spool_path)  # its default one in the temporary directory
                shutil.rmtree(self.workdir, ignore_errors=True)
        log.info("worker %s: stopped (%d jobs played)", self.id, self.jobs_taken)
        return 1 if self.misconfigured else 0

    def _loop(self, session: zenoh.Session) -> None:
        """One thread, one queue of events: slot answers, replies, the end of a round
        trip, signals. At most one round trip is in flight at a time."""
        while True:
            self.life.take(self.running())
            if self.life.stopping.is_set():
                return
            self._report_state(session)
            self._feed_slots()
            now = time.monotonic()
            if self.exchange is None:
                # Results go out at once; asking for jobs waits out a pause (no answer,
                # or the campaign finished).
                want, hold = self._want() if now >= self.next_exchange_at else (0, False)
                due = self.spool.due(time.time())
                if want or due:
                    self._send_exchange(session, due, want, hold)
            winding_down = self.life.draining.is_set() or self.state == WorkerState.DONE
            if (
                winding_down
                and self.exchange is None
                and self.life.may_exit(self.in_hand(), self.spool)
            ):
                return
            self.heartbeat.renew(session, self.slots.jobs() + list(self.backlog))
            self._wait(self._timeout(now))

    def _timeout(self, now: float) -> float:
        if self.exchange is None and self.next_exchange_at > now:
            return min(0.5, self.next_exchange_at - now)
        return 0.5

    def _feed_slots(self) -> None:
        for slot in self.slots.free():
            if not self.backlog:
                break
            job = self.backlog.popleft()
            self.slots.dispatch(slot, job, self.workdir / f"{job.job_id}-a{job.attempt}")
            log.info(
                "worker %s: slot %d plays %s attempt %d (%s vs %s, %s)",
                self.id,
                slot.index,
                job.job_id,
                job.attempt,
                job.formation,
                job.opponent,
                PLURALS[job.situation],
            )

    def _wait(self, timeout: float) -> None:
        """Handle the next event (waiting up to `timeout`) and every one already queued."""
        try:
            event = self.events.get(timeout=timeout)
        except queue.Empty:
            return
        answers: list[messages.Result] = []
        for _ in range(MAX_EVENTS_PER_WAIT):  # then the loop's own work, whatever comes
            self._handle(*event, answers)
            try:
                event = self.events.get_nowait()
            except queue.Empty:
                break
        else:
            self._handle(*event, answers)
        if answers:
            self.spool.put_many(answers)
            self.starved = False  # a slot is free: ask again

    def _handle(self, kind: WorkerEvent, payload: Any, answers: list[messages.Result]) -> None:
        if kind is WorkerEvent.SLOT:
            result = self._take_answer(payload)
            if result is not None:
                answers.append(result)
        elif kind is WorkerEvent.REPLY:
            self._on_reply(*payload)
        elif kind is WorkerEvent.DONE:
            self._on_exchange_done(payload)
        elif kind is WorkerEvent.STOP:
            self.stops_waiting.release()
            answers += self.stops.apply(payload, self.backlog, self.slots, self.id)

    def _on_stop(self, sample: zenoh.Sample) -> None:  # on Zenoh's thread: hand on only
        body = sample.payload.to_bytes()
        if not self.stops_waiting.acquire(blocking=False):
            return  # a flood: the coordinator names its stops again every second
        self.events.put((WorkerEvent.STOP, body if len(body) <= MAX_STOP_BYTES else len(body)))


def _remove_spool(path: Path) -> None:
    """An empty spool of the default place: nothing in it to keep."""
    for suffix in ("", "-wal", "-shm"):
        Path(f"{path}{suffix}").unlink(missing_ok=True)
