"""How a worker starts and stops: it waits for its coordinator's router; the first signal
drains it, the second stops it at once; a draining worker exits once its games are
delivered (or its time to deliver them is up).

Signal handlers only count (a handler interrupts the main thread anywhere, perhaps
holding the very lock an Event or a logger would take); the worker's loop takes the
signals on its own thread (`take`). The node holds one Lifecycle.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable

import zenoh

from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.errors import BusError
from cornerfarm.worker.spool import Spool

log = logging.getLogger("cornerfarm.worker.node")

CONNECT_RETRY_FIRST_S = 1.0
CONNECT_RETRY_MAX_S = 10.0
DRAIN_DELIVERY_S = 30.0
"""While draining, keep trying to deliver spooled results this long; the rest stay spooled."""


class Lifecycle:
    """Draining (no new game; the running ones finish and are delivered) and stopping."""

    def __init__(self, worker: str, wake: Callable[[], None]) -> None:
        self.worker = worker
        self.wake = wake
        """Wakes the worker's loop (a SimpleQueue put: safe in a signal handler)."""
        self.draining = threading.Event()
        self.stopping = threading.Event()
        self.signals = 0
        """SIGTERMs and SIGINTs received; the loop acts on them (`take`)."""
        self.taken = 0
        self.drain_started: float | None = None
        self.told_wait = False

    def install(self) -> None:
        def on_term(signum: int, frame: object) -> None:
            self.signals += 1
            self.wake()

        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, on_term)

    @property
    def signalled(self) -> bool:
        """A signal came that the loop has not taken yet."""
        return self.signals != self.taken

    def take(self, running: int) -> None:
        """The first signal drains, the second stops at once (on the main thread)."""
        while self.taken < self.signals:
            self.taken += 1
            if self.draining.is_set():
                log.warning("worker %s: second signal, stopping now", self.worker)
                self.stopping.set()
            else:
                log.info("worker %s: draining (finishing %d running games)", self.worker,
                         running)  # fmt: skip
                self.draining.set()

    @property
    def winding_down(self) -> bool:
        return self.draining.is_set() or self.stopping.is_set()

    def connect(self, bus: BusConfig, running: Callable[[], int]) -> zenoh.Session | None:
        """Open the session, waiting for the coordinator's router if it is not up yet;
        None if a signal came meanwhile."""
        delay = CONNECT_RETRY_FIRST_S
        while True:
            try:
                return open_session(bus)
            except BusError as exc:
                self.take(running())
                if self.winding_down:
                    return None
                log.warning("worker %s: %s; retrying in %.0f s", self.worker, exc, delay)
                waited = time.monotonic() + delay
                while not self.signalled and time.monotonic() < waited:
                    time.sleep(0.1)
                delay = min(delay * 2, CONNECT_RETRY_MAX_S)

    def may_exit(self, in_hand: int, spool: Spool) -> bool:
        """A winding-down worker exits once it holds no game and its spool is delivered,
        or DRAIN_DELIVERY_S after that if the results do not go (they stay spooled)."""
        if in_hand > 0:
            return False
        if self.drain_started is None:
            self.drain_started = time.monotonic()
        if len(spool) == 0:
            return True
        if not self.told_wait:
            self.told_wait = True
            log.info("worker %s: waiting up to %.0f s to deliver %d result(s) to the "
                     "coordinator; a second signal stops now, keeping them in %s",
                     self.worker, DRAIN_DELIVERY_S, len(spool), spool.path)  # fmt: skip
        if time.monotonic() - self.drain_started > DRAIN_DELIVERY_S:
            log.warning(
                "worker %s: %d results still unacknowledged; they stay in %s and go out "
                "when a worker starts on it (--spool %s)",
                self.worker,
                len(spool),
                spool.path,
                spool.path,
            )
            return True
        return False
