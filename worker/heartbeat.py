"""What a worker says of itself on the bus: its state and counts, and its lease renewals.

`WorkerNode` is a Heartbeat: these run on its one thread, once per turn of its loop.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import MSGPACK
from cornerfarm.common.keys import Keys
from cornerfarm.common.messages import WorkerState
from cornerfarm.worker.slot_pool import SlotPool
from cornerfarm.worker.spool import Spool

STATE_COUNTS_EVERY_S = 1.0
STATE_HEARTBEAT_S = 5.0
DEFAULT_LEASE_S = 60.0
"""The renewal pace while no job is held (nothing to renew then)."""


class Heartbeat:
    """The state and renewal puts of the worker (a mixin of `WorkerNode`)."""

    id: str
    keys: Keys
    host: str
    slots: SlotPool
    backlog: deque[messages.Job]
    spool: Spool
    draining: threading.Event
    state: WorkerState
    jobs_taken: int
    last_renewal: float
    last_state: tuple[str, int, int] | None
    last_state_at: float
    slot_count: int
    running: Callable[[], int]

    def _report_state(self, session: zenoh.Session, force: bool = False) -> None:
        """Publish this worker's own state (running, draining, stopped) when it changes,
        its counts at most once a second, and a heartbeat every STATE_HEARTBEAT_S."""
        state = (
            WorkerState.DRAINING
            if self.draining.is_set() and self.state != WorkerState.STOPPED
            else self.state
        )
        snapshot = (state, self.running(), len(self.spool))
        now = time.monotonic()
        same_state = self.last_state is not None and self.last_state[0] == state
        if not force and same_state:  # a new state goes out at once
            pause = STATE_HEARTBEAT_S if snapshot == self.last_state else STATE_COUNTS_EVERY_S
            if now - self.last_state_at < pause:
                return
        self.last_state, self.last_state_at = snapshot, now
        status = messages.WorkerStatus(
            worker=self.id,
            state=state,
            slots=self.slot_count,
            running=snapshot[1],
            spooled=snapshot[2],
            jobs_taken=self.jobs_taken,
            host=self.host[:255],
        )
        session.put(
            self.keys.worker_state(self.id),
            messages.encode_status(status),
            encoding="application/json",
        )

    def _renew(self, session: zenoh.Session) -> None:
        """Renew every lease held, every third of the shortest lease among them (one job's
        long lease must not leave the others to run out)."""
        held = self.slots.jobs() + list(self.backlog)
        shortest = min((job.lease_s for job in held), default=DEFAULT_LEASE_S)
        now = time.monotonic()
        if now - self.last_renewal < max(0.5, shortest / 3):
            return
        self.last_renewal = now
        if held:
            jobs = [[job.job_id, job.attempt] for job in held]
            session.put(
                self.keys.renew(self.id),
                messages.encode(messages.LeaseRenewal(self.id, jobs)),
                encoding=MSGPACK,
            )
