"""A worker SIGKILLed mid-game takes its game slots with it: nothing plays on unseen."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from cornerfarm.worker.slot import children_of as children

from .farmkit import (
    INTERRUPTED,
    db_value,
    free_port,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_slots_of_a_sigkilled_worker_stop_within_a_second(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port, duration_s=60.0)  # games far longer than the test
    coordinator = start_coordinator(campaign, tmp_path)
    try:
        worker = start_worker(port, tmp_path, "victim", "--slots", "2")
        db = tmp_path / "farm.db"
        leased = "SELECT COUNT(*) FROM jobs WHERE state = 'leased' AND worker = 'victim'"
        wait_for(lambda: (db_value(db, leased) or 0) >= 2, 30, "two games being played")
        slots = children(worker.pid)
        assert len(slots) == 2, slots
        os.kill(
            worker.pid, signal.SIGKILL
        )  # the worker alone: its slots have sessions of their own
        killed = time.monotonic()
        worker.wait(timeout=10)
        wait_for(lambda: not any(alive(pid) for pid in slots), 2.0, "the slots to stop")
        assert time.monotonic() - killed < 2.0
    finally:
        assert stop(coordinator) == INTERRUPTED
