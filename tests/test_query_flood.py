"""Floods of queries on a real coordinator: the farm's own traffic goes on.

Table and progress answers are computed once per batch of events, however many of them
the batch holds, and sent after it; so a stranger asking thousands of times costs the
state thread one computation per batch, and a worker waits for none of them. Selector
queries differ one from another, and one that carries many corners takes tens of
milliseconds (it reads the database and places the team): they are answered on a thread
of their own with a bounded queue; what does not fit is refused at once, "busy", and
counted.
"""

from __future__ import annotations

import json
import sqlite3
import time
import traceback
from pathlib import Path

import pytest
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.common.errors import StoreError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.outbound import AnswerFailedError, BatchAnswers
from cornerfarm.coordinator.selector_desk import MAX_WAITING

from .farmkit import ask, free_port, start_coordinator, stop, write_campaign
from .test_selector import HIGH, positions_db

KEYS = Keys()
FLOOD = 5000
CLUSTERS = 40
SELECTS = 4 * MAX_WAITING
CORNERS = 1000  # the most a Selector query may carry


def _request(worker: str) -> bytes:
    return m.encode(m.JobRequest(worker, 1, ["synthetic"], hold=False))


def test_a_flood_of_table_and_progress_queries_does_not_hold_up_a_worker(
    tmp_path: Path,
) -> None:
    port = free_port()
    opponents = [
        {"name": f"o{i}", "cluster": f"C{i}", "true_rates": {"F1": 0.3, "F2": 0.2}}
        for i in range(CLUSTERS)
    ]
    campaign = write_campaign(tmp_path, port, extra={"opponents": opponents})
    coordinator = start_coordinator(campaign, tmp_path)
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        with open_session(BusConfig(mode="client", connect=(endpoint,))) as session:
            token = session.liveliness().declare_token(KEYS.worker_token("w"))
            (first,) = ask(session, KEYS.jobs("w"), _request("w"))
            assert first is not None and m.decode(first, m.JobBatch).jobs
            pending = [
                session.get(KEYS.table if i % 2 else KEYS.progress_all, timeout=60)
                for i in range(FLOOD)
            ]
            started = time.monotonic()
            (answer,) = session.get(KEYS.jobs("w"), payload=_request("w"), timeout=120)
            body = reply_payload(answer)
            waited = time.monotonic() - started
            assert body is not None and m.decode(body, m.JobBatch).jobs
            assert waited < 2.0, f"a job request waited {waited:.1f} s behind the flood"
            replies = [r for handler in pending for r in handler]
            assert all(isinstance(r, zenoh.Reply) and r.ok is not None for r in replies)
            assert sum(1 for r in replies if str(r.ok.key_expr) == KEYS.table) == FLOOD // 2
            assert all(reply_payload(r) for r in replies)
            token.undeclare()
        assert coordinator.poll() is None
    finally:
        stop(coordinator)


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
                session.get("cornerfarm/select", payload=payload, timeout=60)
                for _ in range(SELECTS)
            ]
            (summary,) = list(session.get("cornerfarm/progress/summary", timeout=10))
            waited = time.monotonic() - started
            assert reply_payload(summary) is not None
            assert waited < 2.0, f"the progress answer waited {waited:.1f} s behind the flood"
            replies = [reply for handler in pending for reply in handler]
            answered = [r for r in replies if r.ok is not None]
            busy = [r for r in replies if r.err is not None]
            assert len(answered) + len(busy) == SELECTS
            assert answered and busy
            assert all("busy" in r.err.payload.to_bytes().decode() for r in busy)
            (after,) = list(session.get("cornerfarm/progress/summary", timeout=10))
            assert json.loads(reply_payload(after))["rejected"] >= len(busy)
        assert coordinator.poll() is None
    finally:
        stop(coordinator)


def test_a_failed_answer_fails_its_batchs_later_queries_with_a_short_error() -> None:
    """Computed once per batch, even when it fails; and raising one exception object
    again would grow its traceback with every query (512 queries: seconds of logging)."""
    answers = BatchAnswers()
    calls = []

    def table() -> str:
        calls.append(1)
        raise StoreError("database disk image is malformed")

    with pytest.raises(StoreError):
        answers.once("table", table)
    depths = []
    for _ in range(50):
        with pytest.raises(AnswerFailedError, match=r"table answer failed.*malformed") as info:
            answers.once("table", table)
        depths.append(len(traceback.extract_tb(info.value.__traceback__)))
    assert calls == [1]
    assert max(depths) == min(depths) <= 3, depths
    answers.clear()  # the next batch computes again
    with pytest.raises(StoreError):
        answers.once("table", table)
    assert calls == [1, 1]
