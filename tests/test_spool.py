"""The worker's spool keeps every result until it is acked, across restarts."""

from __future__ import annotations

from pathlib import Path

from cornerfarm.common import messages as m
from cornerfarm.worker.spool import Spool


def result(job: str, attempt: int = 1) -> m.Result:
    return m.Result(job, attempt, "c", "A", "F1", "a", True, 37, 3, {"goal": 3}, "w")


def test_unacked_results_survive_a_restart(tmp_path: Path) -> None:
    spool = Spool(tmp_path / "s.db")
    spool.put(result("j1"))
    spool.put(result("j2"))
    spool.ack("j1", 1)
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
    spool.ack("nope", 3)
    assert len(spool) == 0
