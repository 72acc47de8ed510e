"""A worker's slots: real slot processes, their answers on the event queue, a death."""

from __future__ import annotations

import os
import queue
import signal
from pathlib import Path
from typing import Any

from cornerfarm.common import messages
from cornerfarm.worker.events import WorkerEvent
from cornerfarm.worker.slot_pool import SlotAnswer, SlotPool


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


def _next(events: queue.SimpleQueue[tuple[WorkerEvent, Any]]) -> SlotAnswer:
    kind, payload = events.get(timeout=30)
    assert kind is WorkerEvent.SLOT and isinstance(payload, SlotAnswer)
    return payload


def test_a_slot_plays_its_job_and_is_free_again(tmp_path: Path) -> None:
    events: queue.SimpleQueue[tuple[WorkerEvent, Any]] = queue.SimpleQueue()
    pool = SlotPool(events)
    pool.start(2)
    try:
        slot = pool.free()[0]
        pool.dispatch(slot, _job("j1"), tmp_path / "j1")
        assert pool.running() == 1 and [j.job_id for j in pool.jobs()] == ["j1"]
        event = _next(events)
        assert event.index == slot.index and event.serial == slot.serial
        assert event.answer["ok"] and event.answer["n"] == 37
        played = pool.take(event)
        assert played is not None
        job, started = played
        assert job is not None and job.job_id == "j1" and started > 0
        assert pool.running() == 0 and len(pool.free()) == 2
    finally:
        pool.stop()
    assert all(s.process.poll() is not None for s in pool.slots)


def test_a_slot_whose_process_dies_is_started_again(tmp_path: Path) -> None:
    events: queue.SimpleQueue[tuple[WorkerEvent, Any]] = queue.SimpleQueue()
    pool = SlotPool(events)
    pool.start(1)
    try:
        first = pool.slots[0].process
        os.killpg(first.pid, signal.SIGKILL)
        event = _next(events)
        assert event.died and "exited with code" in event.answer["reason"]
        assert pool.take(event) == (None, 0.0)  # it played nothing
        assert pool.slots[0].process is not first and pool.slots[0].process.poll() is None
        pool.dispatch(pool.slots[0], _job("j2"), tmp_path / "j2")
        assert _next(events).answer["ok"]
    finally:
        pool.stop()


def test_a_death_reported_twice_restarts_the_slot_once(tmp_path: Path) -> None:
    """A job handed to a process that just died: the failed write and the reader both
    report the death. The first answer fails the job and starts one new process; the
    second names the dead process and is ignored, so no process is orphaned."""
    events: queue.SimpleQueue[tuple[WorkerEvent, Any]] = queue.SimpleQueue()
    pool = SlotPool(events)
    pool.start(1)
    try:
        dead = pool.slots[0]
        os.killpg(dead.process.pid, signal.SIGKILL)
        dead.process.wait()
        pool.dispatch(dead, _job("j3"), tmp_path / "j3")
        first, second = _next(events), _next(events)
        assert {first.serial, second.serial} == {dead.serial} and first.died and second.died
        played = pool.take(first)
        assert played is not None and played[0] is not None and played[0].job_id == "j3"
        replacement = pool.slots[0]
        assert replacement.serial != dead.serial and replacement.process.poll() is None
        assert pool.take(second) is None and pool.ignored == 1
        assert pool.slots[0] is replacement and pool.started == 2
        pool.dispatch(replacement, _job("j4"), tmp_path / "j4")
        event = _next(events)
        assert event.serial == replacement.serial and event.answer["ok"]
    finally:
        pool.stop()
    assert all(s.process.poll() is not None for s in pool.slots)
