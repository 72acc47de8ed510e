"""What strangers on the bus can make the coordinator keep: bounded and forgotten in time.

The worker book and the rejection log are pure (time as an argument); the engine test
uses a real SQLite store; the clock test steps a wall clock by hand.
"""

from __future__ import annotations

from pathlib import Path

from cornerfarm.common import messages as m
from cornerfarm.coordinator.clock import SteadyClock
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.node import CoordinatorOptions
from cornerfarm.coordinator.rejections import RejectionLog
from cornerfarm.coordinator.workers import WorkerBook

from .test_engine import engine_for


def test_the_book_forgets_silent_strangers_and_refuses_past_its_cap() -> None:
    book = WorkerBook(cap=3, expiry_s=10.0)
    for name, seen in (("a", 0.0), ("b", 1.0), ("c", 2.0)):
        assert book.note(name, seen, keep=set) is not None
    # Full, nobody silent for long: the least recently heard stranger makes room.
    assert book.note("d", 5.0, keep=lambda: {"a"}) is not None
    assert sorted(book) == ["a", "c", "d"] and book.forgotten == 1
    # Every record protected: a stranger is refused, a protected worker let in.
    protected = {"a", "c", "d"}
    assert book.note("e", 6.0, keep=lambda: protected) is None
    assert book.note("f", 6.0, keep=lambda: protected | {"f"}) is not None
    assert book.note("g", 20.0, keep=lambda: {"f"}) is not None  # a, c, d silent: forgotten
    assert sorted(book) == ["f", "g"]
    assert book.expire(40.0, keep={"g"}) == 1 and sorted(book) == ["g"]


def test_a_record_keeps_what_the_worker_said() -> None:
    book = WorkerBook()
    record = book.note("w", 1.0, keep=set)
    assert record is not None
    record.asked = 9
    assert record.slots == 9  # nothing reported: what it asks for at once
    record.reported = 2
    assert record.slots == 2 and book.total_asked() == 9 and book.total_slots() == 2


def test_rejections_beyond_the_cap_are_summed_per_kind_and_minute() -> None:
    log = RejectionLog(kept=2)
    written = []
    for i in range(10):
        rows, kept = log.add("jobs", f"junk {i}", 60.0 + i)
        written += rows
        assert kept == (i < 2)
    rows, _ = log.add("renew", "junk", 70.0)  # another kind has its own allowance
    written += rows
    assert [r[3] for r in written] == [1, 1, 1]
    rows, kept = log.add("jobs", "junk next minute", 125.0)
    assert kept and rows[0][1] == "jobs" and rows[0][3] == 8
    assert "8 more refused within the minute; the last: junk 9" in rows[0][2]
    assert rows[-1] == (125.0, "jobs", "junk next minute", 1)
    assert sum(r[3] for r in written + rows) == 12
    assert log.flush() == []


def test_a_flood_costs_a_row_per_minute_and_every_refusal_counts(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        for i in range(5000):
            engine.reject(Event.JOBS, f"junk {i}", 1.0 + i * 0.01)
        engine.housekeeping(100.0, final=True)
    rows = engine.store.conn.execute("SELECT COUNT(*) FROM rejections").fetchone()[0]
    assert rows == 20 + 1
    assert engine.store.rejection_count() == engine.rejected == 5000


def test_strangers_publishing_states_leave_no_record(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    for i in range(100):
        engine.note_worker_state(m.WorkerStatus(f"ghost{i}", m.WorkerState.RUNNING, 4096), 1.0)
    assert len(engine.workers) == 0 and engine.workers.total_slots() == 0
    engine.alive.add("real")
    engine.note_worker_state(m.WorkerStatus("real", m.WorkerState.RUNNING, 2), 1.0)
    assert engine.workers.total_slots() == 2


def test_strangers_filling_the_book_lock_no_real_worker_out(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    engine.workers.cap = 10
    with engine.store.transaction():
        for i in range(50):  # asking for no job: they hold no lease
            engine.lease_jobs(f"stranger{i}", 0, ["synthetic"], 1.0 + i)
        assert len(engine.workers) == 10 and engine.rejected == 0
        assert engine.lease_jobs("real", 1, ["synthetic"], 60.0)  # at once, no 10-minute wait
        engine.alive.add("real")
        for i in range(50, 100):
            engine.lease_jobs(f"stranger{i}", 0, ["synthetic"], 60.0 + i)
    assert "real" in engine.workers and len(engine.workers) == 10


def test_the_steady_clock_does_not_follow_a_step_of_the_wall_clock() -> None:
    wall, mono = [1_000_000.0], [50.0]
    clock = SteadyClock(wall=lambda: wall[0], monotonic=lambda: mono[0])
    assert clock() == 1_000_000.0
    wall[0] += 3600.0  # an NTP step, or a hand-set date
    mono[0] += 2.5
    assert clock() == 1_000_002.5
    assert isinstance(CoordinatorOptions().clock, SteadyClock)


def test_leases_held_over_a_restart_start_a_fresh_term(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, lease_s=10.0)
    with engine.store.transaction():
        (job,) = engine.lease_jobs("w", 1, ["synthetic"], 0.0)
        assert engine.resume_leases(500.0) == 1  # a new run, on another clock origin
        assert engine.expire_leases(505.0) == []
        assert engine.expire_leases(511.0) == [job.job_id]
