"""A flood of Selector queries on a real coordinator: the farm's own traffic goes on.

A query that carries many corners takes the Selector tens of milliseconds (it reads the
database and places the team). The coordinator answers them on a thread of their own,
with a bounded queue, so that a stranger's flood neither delays a fold or a lease, nor
grows without bound: what does not fit is refused at once, "busy", and counted.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.coordinator.selector_desk import MAX_WAITING

from .farmkit import free_port, start_coordinator, stop
from .test_selector import HIGH, positions_db

FLOOD = 4 * MAX_WAITING
CORNERS = 1000  # the most a query may carry


def test_a_flood_of_selector_queries_does_not_hold_up_the_farm(tmp_path: Path) -> None:
    db = positions_db(tmp_path)  # a campaign clustered by positions, its table filled
    with sqlite3.connect(db) as conn:  # as a finished campaign's rows read
        conn.execute(
            "UPDATE association SET reason = 'decided', ranking = CASE formation"
            ' WHEN \'F1\' THEN \'["F1", "F2"]\' ELSE \'["F2", "F1"]\' END'
        )
    conn.close()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    coordinator = start_coordinator(
        tmp_path / "campaign.yaml", tmp_path, "--serve", "--listen", endpoint
    )
    try:
        with open_session(BusConfig(mode="client", connect=(endpoint,))) as session:
            seen = [[[x + 0.2, y] for x, y in HIGH]] * CORNERS
            payload = json.dumps({"team": "Visitor", "corners": seen})
            (first,) = list(session.get("cornerfarm/select", payload=payload, timeout=10))
            assert json.loads(reply_payload(first))["formation"] == "F1"
            started = time.monotonic()
            pending = [
                session.get("cornerfarm/select", payload=payload, timeout=60) for _ in range(FLOOD)
            ]
            (summary,) = list(session.get("cornerfarm/progress/summary", timeout=10))
            waited = time.monotonic() - started
            assert reply_payload(summary) is not None
            assert waited < 2.0, f"the progress answer waited {waited:.1f} s behind the flood"
            replies = [reply for handler in pending for reply in handler]
            answered = [r for r in replies if r.ok is not None]
            busy = [r for r in replies if r.err is not None]
            assert len(answered) + len(busy) == FLOOD
            assert answered and busy
            assert all("busy" in r.err.payload.to_bytes().decode() for r in busy)
            (after,) = list(session.get("cornerfarm/progress/summary", timeout=10))
            assert json.loads(reply_payload(after))["rejected"] >= len(busy)
        assert coordinator.poll() is None
    finally:
        stop(coordinator)
