"""The worker's spool keeps every result until it is acked, across restarts; a request
carries what fits the wire."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import msgspec

from cornerfarm.common import messages as m
from cornerfarm.worker.exchange import MAX_RESULTS_PER_REQUEST, fitting
from cornerfarm.worker.spool import Spool


def result(job: str, attempt: int = 1) -> m.Result:
    return m.Result(job, attempt, "c", "A", "F1", "a", True, 37, 3, {"goal": 3}, "w")


def test_unacked_results_survive_a_restart(tmp_path: Path) -> None:
    spool = Spool(tmp_path / "s.db")
    spool.put(result("j1"))
    spool.put(result("j2"))
    spool.ack(result("j1"))
    spool.close()
    again = Spool(tmp_path / "s.db")
    assert [r.job_id for r in again.due(0.0)] == ["j2"]
    assert len(again) == 1


def test_backoff_delays_and_grows(tmp_path: Path) -> None:
    spool = Spool(tmp_path / "s.db")
    spool.put(result("j1"))
    spool.backoff(result("j1"), now=100.0)
    assert spool.due(100.4) == [] and len(spool.due(100.6)) == 1
    spool.backoff(result("j1"), now=100.6)
    assert spool.due(101.5) == [] and len(spool.due(101.7)) == 1


def test_ack_of_an_unknown_result_is_harmless(tmp_path: Path) -> None:
    spool = Spool(tmp_path / "s.db")
    spool.ack(result("nope", 3))
    assert len(spool) == 0


def test_two_campaigns_results_under_one_job_id_are_kept_and_acked_apart(tmp_path: Path) -> None:
    """Job ids start again in every campaign; a spool kept across campaigns holds both."""
    spool = Spool(tmp_path / "s.db")
    first, second = result("j1"), msgspec.structs.replace(result("j1"), campaign="d")
    spool.put(first)
    spool.put(second)
    assert len(spool) == 2
    spool.ack(first)  # the ack of the result sent: never the other campaign's
    spool.close()
    again = Spool(tmp_path / "s.db")
    assert [(r.campaign, r.job_id) for r in again.due(0.0)] == [("d", "j1")]


def test_a_spool_of_the_first_layout_is_moved_over_keeping_what_it_cannot_read(
    tmp_path: Path,
) -> None:
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as conn:
        conn.execute(
            "CREATE TABLE results (job_id TEXT, attempt INTEGER, body BLOB, stored REAL,"
            " PRIMARY KEY (job_id, attempt))"
        )
        conn.execute("INSERT INTO results VALUES ('j1', 1, ?, 1.0)", (m.encode(result("j1")),))
        conn.execute("INSERT INTO results VALUES ('j2', 1, ?, 2.0)", (b"\x93other version",))
    spool = Spool(path)
    assert [r.job_id for r in spool.due(0.0)] == ["j1"]
    spool.ack(result("j1"))
    spool.close()
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT COUNT(*) FROM results").fetchone() == (0,)
        assert conn.execute("SELECT job_id FROM results_v1").fetchall() == [("j2",)]


def test_a_request_carries_what_fits_the_wire_and_one_result_per_job_attempt() -> None:
    big = [
        msgspec.structs.replace(result(f"j{i}"), provenance={"corners": "x" * 100_000})
        for i in range(20)
    ]
    carried = fitting(big)
    assert 1 <= len(carried) < 20
    assert sum(len(m.encode(r)) for r in carried) <= m.MAX_MESSAGE_BYTES // 2
    huge = msgspec.structs.replace(result("j0"), provenance={"corners": "x" * 700_000})
    assert fitting([huge, *big]) == [huge]  # at least one, even alone over the share
    twin = msgspec.structs.replace(result("j1"), campaign="d")
    assert fitting([result("j1"), twin, result("j2")]) == [result("j1"), result("j2")]
    assert len(fitting([result(f"j{i}") for i in range(100)])) == MAX_RESULTS_PER_REQUEST
