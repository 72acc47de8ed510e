"""What a worker says of itself on the bus: its state and counts, and its lease renewals.

The worker's node holds one Heartbeat and hands it, once per turn of its loop, what is
true now (its state, games running, results spooled, the jobs it holds); the heartbeat
decides when that is worth a put.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import MSGPACK
from cornerfarm.common.keys import Keys
from cornerfarm.common.messages import WorkerState

STATE_COUNTS_EVERY_S = 1.0
STATE_HEARTBEAT_S = 5.0
DEFAULT_LEASE_S = 60.0
"""The renewal pace while no job is held (nothing to renew then)."""


class Heartbeat:
    """One worker's state puts and lease renewals, and when it last sent each."""

    def __init__(self, worker: str, keys: Keys, host: str, slots: int) -> None:
        self.worker = worker
        self.keys = keys
        self.host = host[:255]
        self.slots = slots
        self.last_renewal = 0.0
        self.last_state: tuple[str, int, int] | None = None
        self.last_state_at = 0.0

    def report(
        self,
        session: zenoh.Session,
        state: WorkerState,
        running: int,
        spooled: int,
        jobs_taken: int,
        force: bool = False,
    ) -> None:
        """Publish the worker's own state (running, draining, stopped) when it changes,
        its counts at most once a second, and a heartbeat every STATE_HEARTBEAT_S."""
        snapshot = (state, running, spooled)
        now = time.monotonic()
        same_state = self.last_state is not None and self.last_state[0] == state
        if not force and same_state:  # a new state goes out at once
            pause = STATE_HEARTBEAT_S if snapshot == self.last_state else STATE_COUNTS_EVERY_S
            if now - self.last_state_at < pause:
                return
        self.last_state, self.last_state_at = snapshot, now
        status = messages.WorkerStatus(
            worker=self.worker,
            state=state,
            slots=self.slots,
            running=running,
            spooled=spooled,
            jobs_taken=jobs_taken,
            host=self.host,
        )
        session.put(
            self.keys.worker_state(self.worker),
            messages.encode_status(status),
            encoding="application/json",
        )

    def renew(self, session: zenoh.Session, held: Sequence[messages.Job]) -> None:
        """Renew every lease held, every third of the shortest lease among them (one job's
        long lease must not leave the others to run out)."""
        shortest = min((job.lease_s for job in held), default=DEFAULT_LEASE_S)
        now = time.monotonic()
        if now - self.last_renewal < max(0.5, shortest / 3):
            return
        self.last_renewal = now
        if held:
            jobs = [(job.job_id, job.attempt) for job in held]
            session.put(
                self.keys.renew(self.worker),
                messages.encode(messages.LeaseRenewal(self.worker, jobs)),
                encoding=MSGPACK,
            )
