"""The Selector's answers, on a thread of their own: a flood of queries never holds a fold.

One answer reads the campaign's database (its own read-only connection: the store's WAL
lets it read while the state thread writes) and places the team; with 1,000 corners that
takes about 80 ms. On the state thread, 128 such queries held every result, lease and
progress answer for 9.6 s. Here queries wait in a queue of at most MAX_WAITING; one that
does not fit is refused at once ("busy": ask again) and counted, like every refusal,
by the state thread that writes the store (`refused`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
from collections.abc import Callable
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

Selector = Callable[[messages.SelectQuery], dict[str, Any]]


class SelectorDesk:
    """Answers `cornerfarm/select` queries in order, one at a time, off the state thread."""

    def __init__(self, selector: Selector, key: str, refused: Callable[[str], None]) -> None:
        self.selector = selector
        self.key = key
        self.refused = refused
        """Called with the reason of each refusal, from any thread; it must not block."""
        self.waiting: queue.Queue[zenoh.Query | None] = queue.Queue(maxsize=MAX_WAITING)
        self.thread = threading.Thread(target=self._serve, name="selector", daemon=True)
        self.thread.start()

    def submit(self, query: zenoh.Query) -> None:
        """Queue one query (a Zenoh callback: it returns at once)."""
        try:
            self.waiting.put_nowait(query)
        except queue.Full:
            reason = f"busy: {MAX_WAITING} Selector queries are waiting; ask again in a moment"
            self.refused(reason)
            reply_error(query, reason)

    def close(self) -> None:
        """Answer what is queued, then stop (before the session closes)."""
        self.waiting.put(None)
        self.thread.join()

    def _serve(self) -> None:
        while (query := self.waiting.get()) is not None:
            try:
                self._answer(query)
            except Exception as exc:  # one query must never end the desk
                log.exception("coordinator: a Selector query could not be answered")
                self.refused(f"could not be handled: {type(exc).__name__}: {exc}"[:500])
                with contextlib.suppress(Exception):  # it may have been answered already
                    reply_error(query, "the Selector failed on this query; see its log")

    def _answer(self, query: zenoh.Query) -> None:
        body = payload_of(query)
        if not body:  # `?team=NAME`: checked as the same query
            body = json.dumps({"team": query.parameters.get("team") or ""}).encode()
        try:
            asked = messages.decode_select(body)
        except DecodeError as exc:
            self.refused(str(exc))
            reply_error(query, f"rejected: {exc}")
            return
        try:
            answer = self.selector(asked)
        except CornerfarmError as exc:  # the Selector's own errors, named and counted
            message = f"{type(exc).__name__}: {exc}"
            self.refused(message)
            reply_error(query, message)
            return
        reply(query, self.key, json.dumps(answer), JSON)
