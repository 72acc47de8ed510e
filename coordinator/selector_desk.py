"""The Selector's answers, on a thread of their own: a flood of queries never holds a fold.

One answer reads the campaign's database (its own read-only connection and read
transaction: the store's WAL lets it read while the state thread writes) and places the
team; with 1,000 corners that takes about 80 ms. When they were answered on the state
thread, 128 such queries held every result, lease and progress answer for 9.6 s. Here
queries wait in a queue of at most MAX_WAITING. A query refused (one that does not fit,
"busy", or one that does not decode, or that the Selector cannot place) is handed to
the state thread, which counts it, like every refusal, and answers it once the count is
committed (`take_refusals`). Once the coordinator is stopping, queries still queued and
new ones are told so, and a query refused after the state thread's last look is
answered by the desk itself, uncounted (`close`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import JSON
from cornerfarm.common.errors import CornerfarmError, DecodeError
from cornerfarm.coordinator.replies import payload_of, reply, reply_error

log = logging.getLogger("cornerfarm.coordinator.node")

MAX_WAITING = 32
"""Selector queries queued at most. A match asks once per corner; 32 waiting is a flood
or a hundred matches at once, and at 80 ms each the last waits under 3 s."""
CLOSE_S = 5.0
"""At the end, queued queries are answered for this long at most."""
STOPPING = "the coordinator is stopping; ask again when it is back"

Selector = Callable[[messages.SelectQuery], dict[str, Any]]


@dataclass(frozen=True)
class Refusal:
    query: zenoh.Query
    reason: str
    """What is counted."""
    answer: str
    """The error reply the asker gets."""


class SelectorDesk:
    """Answers `cornerfarm/select` queries in order, one at a time, off the state thread."""

    def __init__(self, selector: Selector, key: str, wake: Callable[[], None]) -> None:
        self.selector = selector
        self.key = key
        self.wake = wake
        """Called when a refusal waits, so that the state thread counts and answers it now."""
        self.refusals: list[Refusal] = []
        self.lock = threading.Lock()
        self.waiting: queue.Queue[zenoh.Query | None] = queue.Queue(maxsize=MAX_WAITING)
        self.closed = threading.Event()
        self.ended = False
        """Set as `close` returns: the state thread takes the refusals once more, and
        those that come later are answered by the desk itself, uncounted."""
        self.thread = threading.Thread(target=self._serve, name="selector", daemon=True)
        self.thread.start()

    def submit(self, query: zenoh.Query) -> None:
        """Queue one query (a Zenoh callback: it returns at once)."""
        with self.lock:  # so that nothing is queued once `close` has set `closed`
            closed = self.closed.is_set()
            try:
                if not closed:
                    self.waiting.put_nowait(query)
                full = False
            except queue.Full:
                full = True
        if closed:
            reply_error(query, STOPPING)
        elif full:
            reason = f"busy: {MAX_WAITING} Selector queries are waiting; ask again in a moment"
            self._refuse(query, reason, reason)

    def take_refusals(self) -> list[Refusal]:
        """The queries refused since the last call: the state thread counts each, then
        answers it with its error."""
        with self.lock:
            taken, self.refusals = self.refusals, []
        return taken

    def close(self, timeout: float = CLOSE_S) -> None:
        """Answer what is queued (for `timeout` seconds at most), then stop; whatever is
        left, or comes later, gets an error reply. Before the session closes. Replies that
        the coordinator is stopping are not refusals of a query: they are not counted."""
        with self.lock:
            self.closed.set()
        deadline = time.monotonic() + timeout
        with contextlib.suppress(queue.Full):
            self.waiting.put(None, timeout=timeout)
        self.thread.join(max(0.0, deadline - time.monotonic()))
        while True:
            try:
                query = self.waiting.get_nowait()
            except queue.Empty:
                break
            if query is not None:
                reply_error(query, STOPPING)
        with contextlib.suppress(queue.Full):  # a thread still answering ends after it
            self.waiting.put_nowait(None)
        with self.lock:  # what is refused from now on is answered at once (`_refuse`)
            self.ended = True

    def _refuse(self, query: zenoh.Query, reason: str, answer: str) -> None:
        with self.lock:
            ended = self.ended
            first = not self.refusals
            if not ended:
                self.refusals.append(Refusal(query, reason, answer))
        if ended:  # the query still gets its answer; nobody is left to count it
            log.info("coordinator: a Selector query refused while stopping: %s", reason)
            reply_error(query, answer)
        elif first:  # the state thread takes them all at once
            self.wake()

    def _serve(self) -> None:
        while (query := self.waiting.get()) is not None:
            try:
                self._answer(query)
            except Exception as exc:  # one query must never end the desk
                log.exception("coordinator: a Selector query could not be answered")
                reason = f"could not be handled: {type(exc).__name__}: {exc}"[:500]
                self._refuse(query, reason, "the Selector failed on this query; see its log")

    def _answer(self, query: zenoh.Query) -> None:
        body = payload_of(query)
        if not body:  # `?team=NAME`: checked as the same query
            body = json.dumps({"team": query.parameters.get("team") or ""}).encode()
        try:
            asked = messages.decode_select(body)
        except DecodeError as exc:
            self._refuse(query, str(exc), f"rejected: {exc}")
            return
        try:
            answer = self.selector(asked)
        except CornerfarmError as exc:  # the Selector's own errors, named and counted
            message = f"{type(exc).__name__}: {exc}"
            self._refuse(query, message, message)
            return
        reply(query, self.key, json.dumps(answer), JSON)
