"""What the coordinator says without being asked to fold anything: progress, the table,
and the games nobody needs any more (the Selector answers on its own thread:
`selector_desk`).

`CoordinatorNode` is an Outbound: these run on its state thread, and whatever Zenoh
refuses (a querier gone, a session closing) is logged, never raised into the loop.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Any

import zenoh

from cornerfarm.common import messages
from cornerfarm.common.bus import JSON, MSGPACK
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.replies import reply
from cornerfarm.coordinator.store import Store

log = logging.getLogger("cornerfarm.coordinator.node")


class Outbound:
    """The coordinator's puts and query answers (a mixin of `CoordinatorNode`)."""

    campaign: Campaign
    store: Store
    engine: Engine
    keys: Keys
    options: Any
    last_progress: list[tuple[str, dict[str, Any]]]

    def table_payload(self) -> dict[str, Any]:
        from cornerfarm.coordinator.table import association_table

        return association_table(self.store, self.campaign.decision.mass)

    def progress_items(self, now: float) -> list[tuple[str, dict[str, Any]]]:
        return progress.items(self.engine, self.keys, now)

    def _publish_progress(self, session: zenoh.Session, now: float) -> None:
        items = self.progress_items(now)
        self.last_progress = items  # read by an in-process dashboard (the demo)
        try:
            for key, body in items:
                session.put(key, json.dumps(body), encoding=JSON)
        except zenoh.ZError as exc:  # the session is closing
            log.info("coordinator: progress not published: %s", exc)

    def _publish_stops(self, session: zenoh.Session) -> None:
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

    def _progress_reply(self, query: zenoh.Query, now: float) -> Callable[[], None]:
        selector = str(query.key_expr)
        items = [
            (k, b)
            for k, b in self.progress_items(now)
            if zenoh.KeyExpr(k).intersects(zenoh.KeyExpr(selector))
        ]

        def send() -> None:
            try:
                for key, body in items:
                    query.reply(key, json.dumps(body), encoding=JSON)
            except zenoh.ZError as exc:  # the querier is gone
                log.info("coordinator: progress reply not delivered: %s", exc)
            finally:
                query.drop()

        return send

    def _reply_json(self, query: zenoh.Query, key: str, body: Any) -> Callable[[], None]:
        return lambda: reply(query, key, json.dumps(body), JSON)
