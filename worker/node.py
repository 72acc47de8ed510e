"""The worker on the bus: pulls jobs for its free slots, runs them, delivers results.

One thread talks to Zenoh; each slot is a process of its own (worker/slot.py) read by
a small thread that only hands its answers on. A result is spooled to disk before it
is sent and forgotten only when the coordinator acks it. SIGTERM drains (no new jobs,
running games finish and are delivered, then exit); a second SIGTERM or Ctrl-C stops
at once, and the leases of the unfinished games run out on the coordinator.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import MSGPACK, BusConfig, open_session, reply_payload
from cornerfarm.common.errors import BusError, DecodeError
from cornerfarm.common.keys import Keys
from cornerfarm.worker.spool import Spool

log = logging.getLogger(__name__)

MAX_RESULTS_PER_REQUEST = 64
REQUEST_TIMEOUT_S = 10.0
"""How long a job request or a result delivery waits for the coordinator's answer."""
IDLE_RETRY_S = 1.0
"""Pause before asking again when the coordinator is unreachable."""
FINISHED_RETRY_S = 5.0
CONNECT_RETRY_FIRST_S = 1.0
CONNECT_RETRY_MAX_S = 10.0
DRAIN_DELIVERY_S = 30.0
"""While draining, keep trying to deliver spooled results this long; the rest stay spooled."""


@dataclass
class WorkerOptions:
    worker_id: str = field(default_factory=lambda: f"{socket.gethostname()}-{os.getpid()}")
    slots: int = 1
    backends: tuple[str, ...] = ("synthetic",)
    spool_path: Path | None = None
    workdir: Path | None = None
    exit_when_done: bool = False
    """Exit once the coordinator says its campaign is finished (demos and tests)."""
    max_jobs: int | None = None
    """Stop asking after this many jobs (benchmarks)."""


@dataclass
class _Slot:
    index: int
    process: subprocess.Popen[str]
    job: messages.Job | None = None
    started: float = 0.0


class WorkerNode:
    """One worker process with `slots` game slots."""

    def __init__(self, bus: BusConfig, prefix: str, options: WorkerOptions) -> None:
        self.bus = bus
        self.keys = Keys(prefix)
        self.options = options
        self.id = options.worker_id
        root = Path(tempfile.gettempdir())
        self.spool = Spool(options.spool_path or root / f"cornerfarm-spool-{self.id}.db")
        self.workdir = options.workdir or root / f"cornerfarm-games-{self.id}"
        self.answers: queue.Queue[tuple[int, dict[str, Any]]] = queue.Queue()
        self.slots: list[_Slot] = []
        self.draining = threading.Event()
        self.stopping = threading.Event()
        self.jobs_taken = 0
        self.state = "starting"
        self.last_renewal = 0.0
        self.last_state: tuple[str, int, int] | None = None
        self.last_state_at = 0.0
        self.drain_started: float | None = None
        self.host = socket.gethostname()

    # -- signals -----------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        def on_term(signum: int, frame: object) -> None:
            if self.draining.is_set():
                log.warning("worker %s: second signal, stopping now", self.id)
                self.stopping.set()
            else:
                log.warning(
                    "worker %s: draining (finishing %d running games)", self.id, self.running()
                )
                self.draining.set()
            self.answers.put((-1, {}))

        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, on_term)

    # -- slots -------------------------------------------------------------------------
    def _start_slot(self, index: int) -> _Slot:
        process = subprocess.Popen(
            [sys.executable, "-m", "cornerfarm.worker.slot"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        slot = _Slot(index, process)
        threading.Thread(
            target=self._read_slot, args=(slot,), daemon=True, name=f"slot-{index}"
        ).start()
        return slot

    def _read_slot(self, slot: _Slot) -> None:
        assert slot.process.stdout is not None
        for line in slot.process.stdout:
            try:
                self.answers.put((slot.index, json.loads(line)))
            except json.JSONDecodeError:
                self.answers.put((slot.index, {"ok": False, "reason": "garbled slot answer"}))
        code = slot.process.wait()
        self.answers.put(
            (
                slot.index,
                {"ok": False, "died": True, "reason": f"game process exited with code {code}"},
            )
        )

    def running(self) -> int:
        return sum(1 for s in self.slots if s.job is not None)

    def free_slots(self) -> list[_Slot]:
        return [s for s in self.slots if s.job is None]

    def _dispatch(self, slot: _Slot, job: messages.Job) -> None:
        slot.job = job
        slot.started = time.monotonic()
        workdir = self.workdir / f"{job.job_id}-a{job.attempt}"
        line = json.dumps({"job": messages.job_to_dict(job), "workdir": str(workdir)})
        assert slot.process.stdin is not None
        try:
            slot.process.stdin.write(line + "\n")
            slot.process.stdin.flush()
        except (BrokenPipeError, OSError):
            self.answers.put(
                (slot.index, {"ok": False, "died": True, "reason": "game process was gone"})
            )
        log.info(
            "worker %s: slot %d plays %s attempt %d (%s vs %s)",
            self.id,
            slot.index,
            job.job_id,
            job.attempt,
            job.formation,
            job.opponent,
        )

    def _take_answer(self, index: int, answer: dict[str, Any]) -> None:
        if index < 0:
            return
        slot = self.slots[index]
        job = slot.job
        if answer.get("died"):
            self.slots[index] = self._start_slot(index)
        if job is None:
            return
        self.slots[index].job = None
        provenance = {
            **answer.get("provenance", {}),
            "worker": self.id,
            "host": self.host,
            "backend": job.backend,
            "seed": job.seed,
            "wall_s": answer.get("wall_s"),
            "children_cpu_s": answer.get("children_cpu_s"),
        }
        ok = bool(answer.get("ok"))
        result = messages.Result(
            job_id=job.job_id,
            attempt=job.attempt,
            campaign=job.campaign,
            cluster=job.cluster,
            formation=job.formation,
            opponent=job.opponent,
            ok=ok,
            n=int(answer.get("n", 0)) if ok else 0,
            k=int(answer.get("k", 0)) if ok else 0,
            outcomes={str(k): int(v) for k, v in answer.get("outcomes", {}).items()},
            worker=self.id,
            reason=str(answer.get("reason", "")),
            provenance=provenance,
        )
        self.spool.put(result)
        if ok:
            log.info("worker %s: %s done, k=%d of n=%d", self.id, job.job_id, result.k, result.n)
        else:
            log.warning("worker %s: %s failed: %s", self.id, job.job_id, result.reason)

    # -- bus ---------------------------------------------------------------------------
    def _exchange(self, session: zenoh.Session, free: int) -> tuple[list[messages.Job], bool]:
        """One round trip: deliver the due spooled results and ask for `free` jobs.

        Returns the jobs leased to us and whether the campaign is finished. Results the
        answer does not acknowledge stay spooled and are retried with back-off.
        """
        now = time.time()
        due = self.spool.due(now)[:MAX_RESULTS_PER_REQUEST]
        request = messages.JobRequest(
            self.id, free, list(self.options.backends), results=[messages.to_dict(r) for r in due]
        )
        jobs: list[messages.Job] = []
        finished = False
        answered = False
        acked: set[tuple[str, int]] = set()
        for reply in session.get(
            self.keys.jobs, payload=messages.encode(request), timeout=REQUEST_TIMEOUT_S
        ):
            body = reply_payload(reply)
            if body is None:
                continue
            try:
                batch = messages.decode(body, messages.JobBatch)
                batch_jobs = [messages.job_from_dict(j) for j in batch.jobs]
                acks = [messages.ack_from_dict(a) for a in batch.acks]
            except DecodeError as exc:
                log.error("worker %s: bad job batch: %s", self.id, exc)
                continue
            answered = True
            jobs.extend(batch_jobs)
            finished = finished or batch.finished
            for ack in acks:
                acked.add((ack.job_id, ack.attempt))
                self.spool.ack(ack.job_id, ack.attempt)
                if ack.status not in ("folded", "duplicate"):
                    log.warning(
                        "worker %s: %s attempt %d %s: %s",
                        self.id,
                        ack.job_id,
                        ack.attempt,
                        ack.status,
                        ack.reason,
                    )
        for result in due:
            if (result.job_id, result.attempt) not in acked:
                self.spool.backoff(result, now)
        if not answered and free > 0:
            self.draining.wait(IDLE_RETRY_S)
        return jobs, finished

    def _report_state(self, session: zenoh.Session, force: bool = False) -> None:
        """Publish this worker's own state (running, draining, stopped) when it changes."""
        state = "draining" if self.draining.is_set() and self.state != "stopped" else self.state
        snapshot = (state, self.running(), len(self.spool))
        now = time.monotonic()
        if not force and snapshot == self.last_state and now - self.last_state_at < 5.0:
            return
        self.last_state, self.last_state_at = snapshot, now
        body = {
            "worker": self.id,
            "state": state,
            "running": snapshot[1],
            "spooled": snapshot[2],
            "slots": self.options.slots,
            "jobs_taken": self.jobs_taken,
            "host": self.host,
        }
        session.put(self.keys.worker_state(self.id), json.dumps(body), encoding="application/json")

    def _renew(self, session: zenoh.Session, lease_s: float) -> None:
        now = time.monotonic()
        if now - self.last_renewal < max(0.5, lease_s / 3):
            return
        self.last_renewal = now
        jobs = [[s.job.job_id, s.job.attempt] for s in self.slots if s.job is not None]
        if jobs:
            session.put(
                self.keys.renew,
                messages.encode(messages.LeaseRenewal(self.id, jobs)),
                encoding=MSGPACK,
            )

    # -- main loop ---------------------------------------------------------------------
    def run(self) -> int:
        self.slots = [self._start_slot(i) for i in range(self.options.slots)]
        lease_s = 60.0
        try:
            session = self._connect()
            if session is None:
                return 0
            with session:
                token = session.liveliness().declare_token(self.keys.worker_token(self.id))
                log.info(
                    "worker %s: connected to %s with %d slots (%s), %d results spooled",
                    self.id,
                    ", ".join(self.bus.connect),
                    self.options.slots,
                    ", ".join(self.options.backends),
                    len(self.spool),
                )
                self.state = "running"
                while not self.stopping.is_set():
                    self._report_state(session)
                    self._drain_answers(block=False)
                    winding_down = self.draining.is_set() or self.state == "done"
                    taken_all = (
                        self.options.max_jobs is not None
                        and self.jobs_taken >= self.options.max_jobs
                    )
                    want = 0 if winding_down or taken_all else len(self.free_slots())
                    if want or self.spool.due(time.time()):
                        jobs, finished = self._exchange(session, want)
                        for slot, job in zip(self.free_slots(), jobs, strict=False):
                            lease_s = job.lease_s
                            self.jobs_taken += 1
                            self._dispatch(slot, job)
                        if finished and self.running() == 0 and not winding_down:
                            if self.options.exit_when_done:
                                self.state = "done"
                            else:
                                self._drain_answers(block=True, timeout=FINISHED_RETRY_S)
                    if winding_down and self._may_exit():
                        break
                    self._renew(session, lease_s)
                    if not want:
                        self._drain_answers(block=True)
                self.state = "stopped"
                self._report_state(session, force=True)
                token.undeclare()
        finally:
            self._stop_slots()
            self.spool.close()
        log.info("worker %s: stopped (%d jobs played)", self.id, self.jobs_taken)
        return 0

    def _connect(self) -> zenoh.Session | None:
        """Open the session, waiting for the coordinator's router if it is not up yet."""
        delay = CONNECT_RETRY_FIRST_S
        while True:
            try:
                return open_session(self.bus)
            except BusError as exc:
                if self.draining.is_set() or self.stopping.is_set():
                    return None
                log.warning("worker %s: %s; retrying in %.0f s", self.id, exc, delay)
                self.draining.wait(delay)
                delay = min(delay * 2, CONNECT_RETRY_MAX_S)

    def _may_exit(self) -> bool:
        if self.running() > 0:
            return False
        if self.drain_started is None:
            self.drain_started = time.monotonic()
        if len(self.spool) == 0:
            return True
        if time.monotonic() - self.drain_started > DRAIN_DELIVERY_S:
            log.warning(
                "worker %s: %d results still unacknowledged; they stay in %s and are "
                "sent at the next start",
                self.id,
                len(self.spool),
                self.spool.path,
            )
            return True
        return False

    def _drain_answers(self, block: bool, timeout: float = 0.5) -> None:
        try:
            item = self.answers.get(timeout=timeout) if block else self.answers.get_nowait()
        except queue.Empty:
            return
        self._take_answer(*item)
        while True:
            try:
                self._take_answer(*self.answers.get_nowait())
            except queue.Empty:
                return

    def _stop_slots(self) -> None:
        for slot in self.slots:
            if slot.process.poll() is None:
                try:
                    if slot.process.stdin:
                        slot.process.stdin.close()
                    if slot.job is not None:
                        os.killpg(slot.process.pid, signal.SIGTERM)
                    slot.process.wait(timeout=10)
                except (subprocess.TimeoutExpired, ProcessLookupError, OSError):
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(slot.process.pid, signal.SIGKILL)
                    slot.process.wait()
