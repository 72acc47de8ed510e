"""A result is bound to its lease: only the worker a game was handed to holds its token.

The engine's checks without the bus (a wrong or missing token refused and counted, the
real lease undisturbed, tokens across a restart of the store); then a real farm with a
forger that reads everything a client can read and still cannot fold a result, and a
spooled result that folds after both the coordinator and the worker were killed.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import msgspec
import pytest
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.store import JobState, Store

from .farmkit import (
    INTERRUPTED,
    ask,
    db_value,
    free_port,
    ledger_matches_posteriors,
    logs,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)
from .test_engine import engine_for, play


def _lease(engine: Engine, worker: str = "w", now: float = 1.0) -> m.Job:
    with engine.store.transaction():
        (job,) = engine.lease_jobs(worker, 1, ["synthetic"], now)
    return job


def _accept(engine: Engine, result: m.Result, now: float = 2.0) -> m.Ack:
    with engine.store.transaction():
        return engine.accept_result(result, now)


def test_each_attempt_gets_its_own_128_bit_token(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    first = _lease(engine)
    assert re.fullmatch(r"[0-9a-f]{32}", first.lease_token) and first.lease_token != m.NO_TOKEN
    with engine.store.transaction():
        engine.worker_lost("w", 1.5)  # the job is queued again: a new attempt, a new token
        again = next(
            j for j in engine.lease_jobs("w2", 8, ["synthetic"], 2.0) if j.job_id == first.job_id
        )
    assert again.attempt == first.attempt + 1 and again.lease_token != first.lease_token
    stale = msgspec.structs.replace(play(first), worker="w2")  # the old attempt's token
    assert _accept(engine, stale).status == m.AckStatus.REJECTED


@pytest.mark.parametrize("token", ["f" * 32, m.NO_TOKEN], ids=["someone else's token", "no token"])
def test_a_wrong_or_missing_token_is_refused_counted_and_the_lease_undisturbed(
    tmp_path: Path, token: str
) -> None:
    engine = engine_for(tmp_path)
    job = _lease(engine)
    rejected = engine.rejected
    for forged in (
        msgspec.structs.replace(play(job), lease_token=token, k=37, outcomes={"goal": 37}),
        msgspec.structs.replace(play(job, ok=False, reason="boom"), lease_token=token),
    ):
        ack = _accept(engine, forged)
        assert ack.status == m.AckStatus.REJECTED and "wrong lease token" in ack.reason
    # A result entry that does not decode, naming the job, attempt and worker, but not
    # the token: answered for good, and the real game is not failed by it.
    entry = {**m.to_dict(play(job)), "lease_token": token, "n": -1}
    with engine.store.transaction():
        final = engine.undecodable_result(entry, "bad counts", 2.0)
    assert final is not None and final.status == m.AckStatus.REJECTED
    assert engine.rejected == rejected + 2
    row = engine.store.jobs.job(job.job_id)
    assert row is not None and row.state == JobState.LEASED and row.attempt == job.attempt
    assert row.worker == "w" and row.failures == 0
    assert engine.store.ledger() == []
    assert _accept(engine, play(job)).status == m.AckStatus.FOLDED  # the holder's own


def test_the_holders_failed_game_and_undecodable_result_still_count_as_failures(
    tmp_path: Path,
) -> None:
    engine = engine_for(tmp_path)
    job = _lease(engine)
    assert _accept(engine, play(job, ok=False, reason="crash")).status == m.AckStatus.RETRY
    job = _lease(engine, now=3.0)
    entry = {**m.to_dict(play(job)), "n": -1}  # its own token
    with engine.store.transaction():
        ack = engine.undecodable_result(entry, "bad counts", 4.0)
    assert ack is not None and ack.status == m.AckStatus.RETRY


def test_a_token_survives_a_restart_of_the_store(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    job = _lease(engine)
    path = engine.store.path
    engine.store.close()
    store = Store.create_or_resume(path, engine.campaign)
    again = Engine(engine.campaign, store)
    with store.transaction():
        again.resume_leases(5.0)
        again.replan_all(5.0)
    assert _accept(again, play(job), now=6.0).status == m.AckStatus.FOLDED
    assert store.jobs.job(job.job_id).token is None  # type: ignore[union-attr]  # done: forgotten


@pytest.mark.parametrize(
    ("token", "expected"),
    [
        ("abc", "at `$.lease_token`"),
        ("F" * 32, "at `$.lease_token`"),
        (12345, "Expected `str`, got `int` - at `$.lease_token`"),
        ("0" * 33, "at `$.lease_token`"),
    ],
)
def test_a_token_of_the_wrong_length_or_type_does_not_decode(token: object, expected: str) -> None:
    result = m.Result("j1", 1, "c", "A", "F1", "a", True, 37, 1, {"goal": 1}, "w")
    body = {"type": "result", "schema": m.SCHEMA, **m.to_dict(result), "lease_token": token}
    with pytest.raises(DecodeError, match=re.escape(expected)):
        m.decode(msgspec.msgpack.encode(body), m.Result)


def test_a_token_is_never_repr_printed_with_its_row() -> None:
    from cornerfarm.coordinator.schema import JobRow

    row = JobRow("j1", 1, "A", "F1", "a", 3, 1, JobState.LEASED, "w", 9.0, 0, "a" * 32)
    assert "a" * 32 not in repr(row)


def _tokens_seen(db: Path, seen: set[str], stop_event: threading.Event) -> None:
    """Every token the database holds while the farm runs (what must never leak)."""
    while not stop_event.is_set():
        if db.exists():
            try:
                store = Store.read_only(db)
                try:
                    rows = store.conn.execute("SELECT token FROM jobs WHERE token IS NOT NULL")
                    seen.update(t for (t,) in rows)
                finally:
                    store.close()
            except Exception:
                pass
        stop_event.wait(0.05)


def test_a_client_that_reads_everything_cannot_fold_a_result_and_never_sees_a_token(
    tmp_path: Path,
) -> None:
    """The forger subscribes to every progress topic, learns the jobs leased to the real
    worker, and sends well-formed results for them under its name, 37 goals out of 37:
    each is refused and counted; the worker's own results fold; the campaign ends right.
    No token appears on a progress topic, in a log, in the monitor's or the table's
    output."""
    port = free_port()
    campaign = write_campaign(tmp_path, port, duration_s=1.0)
    db = tmp_path / "farm.db"
    keys = Keys()
    tokens: set[str] = set()
    stop_event = threading.Event()
    watcher = threading.Thread(target=_tokens_seen, args=(db, tokens, stop_event), daemon=True)
    watcher.start()
    coordinator = start_coordinator(campaign, tmp_path)
    worker = start_worker(port, tmp_path, "w1", "--slots", "2", "--exit-when-done")
    samples: list[bytes] = []
    forged = 0
    try:
        bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
        with open_session(bus) as session:
            running: dict[str, tuple[str, ...]] = {}

            def on_sample(sample: zenoh.Sample) -> None:
                body = sample.payload.to_bytes()
                samples.append(body)
                if "/progress/worker/" in str(sample.key_expr):
                    state = json.loads(body)
                    running[state["worker"]] = tuple(state.get("running", ()))

            subscriber = session.declare_subscriber(keys.progress_all, on_sample)
            wait_for(lambda: bool(running.get("w1")), 30, "a job leased to w1 on the progress")
            seen_jobs: set[str] = set()
            while worker.poll() is None and forged < 6:
                for job_id in running.get("w1", ()):
                    if job_id in seen_jobs:
                        continue
                    seen_jobs.add(job_id)
                    row = _row(db, job_id)
                    if row is None:
                        continue
                    attempt, cluster, formation, opponent = row
                    lie = m.Result(
                        job_id, attempt, "farmtest", cluster, formation, opponent, True,
                        37, 37, {"goal": 37}, "w1",
                    )  # fmt: skip
                    (reply,) = ask(session, keys.results("w1"), m.encode(lie))
                    assert reply is not None
                    ack = m.decode(reply, m.Ack)
                    if ack.status == m.AckStatus.DUPLICATE:  # its game folded first
                        continue
                    assert ack.status == m.AckStatus.REJECTED, ack
                    assert "wrong lease token" in ack.reason
                    forged += 1
                threading.Event().wait(0.05)
            subscriber.undeclare()
        assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
        assert worker.wait(timeout=60) == 0, logs(tmp_path)
        assert forged >= 3, forged
        assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE k = 37") == 0
        assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker != 'w1'") == 0
        assert (db_value(db, "SELECT SUM(count) FROM rejections") or 0) >= forged
        assert ledger_matches_posteriors(db)
        stop_event.set()
        watcher.join()
        outputs = [
            _run("table", "--db", str(db), "--format", "json"),
            _run("table", "--db", str(db)),
        ]
        text = "\n".join([*(s.decode(errors="replace") for s in samples), *outputs, logs(tmp_path)])
        text += "".join(p.read_text() for p in tmp_path.glob("*.log"))
        assert len(tokens) >= 3, "the watcher saw no tokens"
        leaked = [t for t in tokens if t in text]
        assert leaked == [], f"tokens in what clients and logs show: {leaked}"
    finally:
        stop_event.set()
        stop(worker)
        stop(coordinator)


def _row(db: Path, job_id: str) -> tuple[int, str, str, str] | None:
    store = Store.read_only(db)
    try:
        row = store.jobs.job(job_id)
        return None if row is None else (row.attempt, row.cluster, row.formation, row.opponent)
    finally:
        store.close()


def _run(*args: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return done.stdout + done.stderr


def test_a_spooled_result_folds_after_both_the_coordinator_and_its_worker_were_killed(
    tmp_path: Path,
) -> None:
    """The worker's game ends while the coordinator is down, so its result (and its
    token) waits in the spool; the worker is killed too. Both start again: the spooled
    result folds under its first lease."""
    port = free_port()
    campaign = write_campaign(tmp_path, port, duration_s=3.0)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    worker = start_worker(port, tmp_path, "w1", "--slots", "1")
    try:
        wait_for(
            lambda: db_value(db, "SELECT COUNT(*) FROM jobs WHERE state = 'leased'") == 1,
            30,
            "a leased game",
        )
        job_id, attempt = _leased(db)
        os.killpg(coordinator.pid, signal.SIGKILL)
        coordinator.wait()
        log = tmp_path / "w1.log"
        wait_for(lambda: f"game {job_id}" in log.read_text(), 30, "the game's end")
        wait_for(lambda: _spooled(tmp_path / "spool-w1.db") == 1, 10, "the spooled result")
        os.killpg(worker.pid, signal.SIGKILL)
        worker.wait()
        coordinator = start_coordinator(campaign, tmp_path)
        worker = start_worker(port, tmp_path, "w1", "--slots", "1", "--exit-when-done")
        wait_for(
            lambda: (
                db_value(db, "SELECT attempt FROM ledger WHERE job_id = ?", (job_id,)) == attempt
            ),
            30,
            f"{job_id} attempt {attempt} folded",
        )
        assert db_value(db, "SELECT worker FROM ledger WHERE job_id = ?", (job_id,)) == "w1"
    finally:
        assert stop(worker) in (0, -signal.SIGTERM, 130), logs(tmp_path)
        assert stop(coordinator) in (0, INTERRUPTED), logs(tmp_path)


def _leased(db: Path) -> tuple[str, int]:
    store = Store.read_only(db)
    try:
        (job,) = store.jobs.rows(JobState.LEASED)
        return job.job_id, job.attempt
    finally:
        store.close()


def _spooled(path: Path) -> int:
    import sqlite3

    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return int(conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.Error:
        return -1
