"""A worker's slots: real slot processes, their answers on the event queue, a death."""

from __future__ import annotations

import os
import queue
import signal
from pathlib import Path
from typing import Any

from cornerfarm.common import messages
from cornerfarm.worker.slot_pool import SlotPool


def _job(job_id: str) -> messages.Job:
    return messages.Job(
        job_id=job_id,
        attempt=1,
        campaign="c",
        cluster="1",
        formation="F1",
        opponent="o",
        seed=3,
        corner_kicks=37,
        success=["goal"],
        backend="synthetic",
        lease_s=30.0,
        params={"true_rate": 0.5},
    )


def _next(events: queue.Queue[tuple[str, Any]]) -> tuple[int, dict[str, Any]]:
    kind, payload = events.get(timeout=30)
    assert kind == "slot"
    return payload


def test_a_slot_plays_its_job_and_is_free_again(tmp_path: Path) -> None:
    events: queue.Queue[tuple[str, Any]] = queue.Queue()
    pool = SlotPool(events)
    pool.start(2)
    try:
        slot = pool.free()[0]
        pool.dispatch(slot, _job("j1"), tmp_path / "j1")
        assert pool.running() == 1 and [j.job_id for j in pool.jobs()] == ["j1"]
        index, answer = _next(events)
        assert index == slot.index and answer["ok"] and answer["n"] == 37
        job, started = pool.finish(index, restart=False)
        assert job is not None and job.job_id == "j1" and started > 0
        assert pool.running() == 0 and len(pool.free()) == 2
    finally:
        pool.stop()
    assert all(s.process.poll() is not None for s in pool.slots)


def test_a_slot_whose_process_dies_is_started_again(tmp_path: Path) -> None:
    events: queue.Queue[tuple[str, Any]] = queue.Queue()
    pool = SlotPool(events)
    pool.start(1)
    try:
        first = pool.slots[0].process
        os.killpg(first.pid, signal.SIGKILL)
        index, answer = _next(events)
        assert answer["died"] and "exited with code" in answer["reason"]
        assert pool.finish(index, restart=True) == (None, 0.0)  # it played nothing
        assert pool.slots[0].process is not first and pool.slots[0].process.poll() is None
        pool.dispatch(pool.slots[0], _job("j2"), tmp_path / "j2")
        _, answer = _next(events)
        assert answer["ok"]
    finally:
        pool.stop()
