"""What the coordinator says without being asked to fold anything: progress, the table,
and the games nobody needs any more (the Selector answers on its own thread:
`selector_desk`).

The node holds one Outbound; it runs on the node's state thread, and whatever Zenoh
refuses (a querier gone, a session closing) is logged, never raised into the loop.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import JSON, MSGPACK
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import CornerfarmError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.replies import reply
from cornerfarm.coordinator.store import Store

log = logging.getLogger("cornerfarm.coordinator.node")


class Outbound:
    """The coordinator's puts and query answers."""

    def __init__(self, campaign: Campaign, store: Store, engine: Engine, keys: Keys) -> None:
        self.campaign = campaign
        self.store = store
        self.engine = engine
        self.keys = keys
        self.last_progress: list[tuple[str, dict[str, Any]]] = []
        """The progress last published (an in-process dashboard reads it: the demo)."""
        self.answers = BatchAnswers()
        """Table and progress bodies of this batch of events (`BatchAnswers.once`)."""

    def table_payload(self) -> dict[str, Any]:
        from cornerfarm.coordinator.table import association_table

        return association_table(self.store, self.campaign.decision.mass, self.engine.odd.flags)

    def progress_items(self, now: float) -> list[tuple[str, dict[str, Any]]]:
        return progress.items(self.engine, self.keys, now)

    def publish_progress(self, session: zenoh.Session, now: float) -> None:
        items = self.progress_items(now)
        self.last_progress = items  # read by an in-process dashboard (the demo)
        try:
            for key, body in items:
                session.put(key, json.dumps(body), encoding=JSON)
        except zenoh.ZError as exc:  # the session is closing
            log.info("coordinator: progress not published: %s", exc)

    def publish_stops(self, session: zenoh.Session) -> None:
        """Tell the workers which leased games nobody needs any more, so that they stop
        them; again every second while any is leased (a put may be lost)."""
        stop = self.engine.games_to_stop()
        if not stop:
            return
        try:
            session.put(
                self.keys.stop,
                messages.encode(messages.StopGames(campaign=self.campaign.name, jobs=stop)),
                encoding=MSGPACK,
            )
        except zenoh.ZError as exc:  # the session is closing: the leases cover it
            log.info("coordinator: stop-games not published: %s", exc)

    def progress_reply(self, query: zenoh.Query, now: float) -> Callable[[], None]:
        asked = str(query.key_expr)

        def matching() -> list[tuple[str, str]]:
            wanted = zenoh.KeyExpr(asked)
            bodies = self.answers.once("progress", lambda: self._progress_bodies(now))
            return [(k, b) for k, b in bodies if zenoh.KeyExpr(k).intersects(wanted)]

        items = self.answers.once(f"progress {asked}", matching)

        def send() -> None:
            try:
                for key, body in items:
                    query.reply(key, body, encoding=JSON)
            except zenoh.ZError as exc:  # the querier is gone
                log.info("coordinator: progress reply not delivered: %s", exc)
            finally:
                query.drop()

        return send

    def table_reply(self, query: zenoh.Query) -> Callable[[], None]:
        body = self.answers.once("table", lambda: json.dumps(self.table_payload()))
        return lambda: reply(query, self.keys.table, body, JSON)

    def _progress_bodies(self, now: float) -> list[tuple[str, str]]:
        return [(key, json.dumps(body)) for key, body in self.progress_items(now)]


class AnswerFailedError(CornerfarmError):
    """A table or progress answer whose computation already failed in this batch."""


@dataclass(frozen=True)
class _Failed:
    """A computation of this batch that raised (see `Outbound._once`)."""

    reason: str


class BatchAnswers:
    """What one batch of events computed for its queries: each answer at most once."""

    def __init__(self) -> None:
        self.computed: dict[str, Any] = {}

    def clear(self) -> None:
        self.computed = {}

    def once(self, name: str, compute: Callable[[], Any]) -> Any:
        """`compute()` at most once per batch of events: a batch's table or progress
        queries, however many, cost one computation (`clear` starts each batch). One
        that raised fails each later query of the batch too, each then refused and
        counted by the event's containment, without computing again: the first query's
        error carries the traceback, the later ones a fresh short error (raising one
        exception object again would grow its traceback query by query)."""
        if name not in self.computed:
            try:
                self.computed[name] = compute()
            except Exception as exc:
                self.computed[name] = _Failed(f"{type(exc).__name__}: {exc}")
                raise
        value = self.computed[name]
        if isinstance(value, _Failed):
            raise AnswerFailedError(f"the {name} answer failed in this batch: {value.reason}")
        return value
