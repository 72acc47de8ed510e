"""The farm end to end: a real coordinator, real worker processes, real Zenoh on loopback.

Each test runs a small two-cluster campaign (clusters A and B, formations F1 and F2,
clear winners: A -> F2, B -> F1) and checks the ledger against the posteriors.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
from pathlib import Path

import msgspec
import pytest
import yaml
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.store import Store
from cornerfarm.worker.spool import Spool

from .farmkit import (
    INTERRUPTED,
    ask,
    association,
    db_value,
    free_port,
    ledger_matches_posteriors,
    logs,
    result_for,
    run_to_the_end,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)

EXPECTED = {"A": "F2", "B": "F1"}


def test_campaign_runs_to_the_end(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    run_to_the_end(campaign, tmp_path, port)
    db = tmp_path / "farm.db"
    assert association(db) == EXPECTED
    assert ledger_matches_posteriors(db)
    assert db_value(db, "SELECT COUNT(*) FROM ledger") == db_value(
        db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"
    )
    assert "F2" in (tmp_path / "coordinator.log").read_text()


def test_sigkilled_worker_job_is_reissued_and_counted_once(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port, duration_s=1.0)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    victim = start_worker(port, tmp_path, "victim", "--slots", "1")
    wait_for(
        lambda: (
            db_value(db, "SELECT job_id FROM jobs WHERE state = 'leased' AND worker = 'victim'")
            is not None
        ),
        30,
        "a job leased to victim",
    )
    killed_job = db_value(db, "SELECT job_id FROM jobs WHERE worker = 'victim'")
    os.killpg(victim.pid, signal.SIGKILL)
    victim.wait()
    wait_for(
        lambda: db_value(db, "SELECT state FROM jobs WHERE job_id = ?", (killed_job,)) == "queued",
        15,
        "the killed worker's job to be re-issued",
    )
    rescuer = start_worker(port, tmp_path, "rescuer", "--slots", "2", "--exit-when-done")
    assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
    assert rescuer.wait(timeout=60) == 0
    assert db_value(db, "SELECT attempt FROM jobs WHERE job_id = ?", (killed_job,)) >= 2
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE job_id = ?", (killed_job,)) == 1
    assert db_value(db, "SELECT worker FROM ledger WHERE job_id = ?", (killed_job,)) == "rescuer"
    assert ledger_matches_posteriors(db)
    assert association(db) == EXPECTED


def test_coordinator_killed_and_restarted_loses_and_doubles_nothing(tmp_path: Path) -> None:
    port = free_port()
    rates = {"a1": {"F1": 0.30, "F2": 0.42}, "b1": {"F1": 0.45, "F2": 0.30}}
    campaign = write_campaign(tmp_path, port, duration_s=0.2, rates=rates)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    workers = [
        start_worker(port, tmp_path, f"w{i}", "--slots", "2", "--exit-when-done") for i in range(2)
    ]
    wait_for(
        lambda: (db_value(db, "SELECT COUNT(*) FROM ledger") or 0) >= 4, 60, "four folded games"
    )
    os.killpg(coordinator.pid, signal.SIGKILL)
    coordinator.wait()
    folded_before = db_value(db, "SELECT COUNT(*) FROM ledger")
    assert ledger_matches_posteriors(db)
    # each worker says that its coordinator went away, and, later, that it is back
    wait_for(lambda: "does not answer on" in (tmp_path / "w0.log").read_text(), 20, "lost")
    coordinator = start_coordinator(campaign, tmp_path)
    assert coordinator.wait(timeout=180) == 0, logs(tmp_path)
    assert all(w.wait(timeout=60) == 0 for w in workers), logs(tmp_path)
    said = (tmp_path / "w0.log").read_text()
    assert "the coordinator does not answer on cornerfarm/jobs/w0" in said
    assert "the coordinator answers again, after" in said
    assert db_value(db, "SELECT COUNT(*) FROM ledger") > folded_before
    assert ledger_matches_posteriors(db)
    assert db_value(db, "SELECT COUNT(*) FROM ledger") == db_value(
        db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"
    )
    assert set(association(db)) == {"A", "B"}


def test_malformed_and_duplicate_messages_are_rejected_never_folded(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    keys = Keys()
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:
            token = session.liveliness().declare_token(keys.worker_token("tester"))
            assert ask(session, keys.jobs("tester"), b"\xc1 not msgpack") == [None]
            request = m.encode(m.JobRequest("tester", 1, ["synthetic"]))
            (body,) = ask(session, keys.jobs("tester"), request)
            job = m.job_from_dict(m.decode(body, m.JobBatch).jobs[0])
            good = result_for(job, "tester")

            def ack(result: m.Result) -> m.Ack:
                (reply,) = ask(session, keys.results("tester"), m.encode(result))
                return m.decode(reply, m.Ack)

            bad = {
                "unknown job": msgspec.structs.replace(good, job_id="j9999999"),
                "stale attempt": msgspec.structs.replace(good, attempt=job.attempt + 1),
                "not tester2": msgspec.structs.replace(good, worker="tester2"),
                "campaign": msgspec.structs.replace(good, campaign="other"),
                "wrong lease token": msgspec.structs.replace(good, lease_token="f" * 32),
                "wrong (no) lease token": msgspec.structs.replace(good, lease_token=m.NO_TOKEN),
            }
            for reason, result in bad.items():
                answer = ack(result)
                assert answer.status == "rejected" and reason.split()[0] in answer.reason
            assert ask(session, keys.results("tester"), b"garbage") == [None]
            wrong_schema = m.encode(good).replace(b"\xa6schema\x01", b"\xa6schema\x02")
            assert ask(session, keys.results("tester"), wrong_schema) == [None]
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 0
            assert ack(good).status == "folded"
            assert ack(good).status == "duplicate"
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 1
            assert db_value(db, "SELECT k FROM ledger") == 9
            replies = list(session.get(keys.progress_summary, timeout=10))
            summary = json.loads(reply_payload(replies[0]))
            assert summary["rejected"] == 10  # impossible counts: tests/test_hostile_values.py
            assert summary["games_done"] == 1
            token.undeclare()
        assert ledger_matches_posteriors(db)
        assert coordinator.poll() is None
    finally:
        assert stop(coordinator) == INTERRUPTED


def test_a_stopping_coordinator_answers_a_held_request_with_its_acks(tmp_path: Path) -> None:
    """A job request that carries a result and waits for a job (a long poll) is answered
    when the coordinator stops: the result is folded, so its ack goes, with no jobs."""
    port = free_port()
    coordinator = start_coordinator(write_campaign(tmp_path, port), tmp_path)
    db = tmp_path / "farm.db"
    keys = Keys()
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:
            token = session.liveliness().declare_token(keys.worker_token("tester"))
            (body,) = ask(
                session, keys.jobs("tester"), m.encode(m.JobRequest("tester", 64, ["synthetic"]))
            )
            jobs = [m.job_from_dict(j) for j in m.decode(body, m.JobBatch).jobs]
            assert db_value(db, "SELECT COUNT(*) FROM jobs WHERE state = 'queued'") == 0
            # One result back; the round waits for the others, so no job is queued and
            # the request is held.
            carrying = m.JobRequest(
                "tester", 1, ["synthetic"], [m.to_dict(result_for(jobs[0], "tester"))], hold=True
            )
            pending = session.get(keys.jobs("tester"), payload=m.encode(carrying), timeout=10)
            wait_for(lambda: db_value(db, "SELECT COUNT(*) FROM ledger") == 1, 5, "the fold")
            os.killpg(coordinator.pid, signal.SIGTERM)
            replies = [reply_payload(r) for r in pending]
            token.undeclare()
        assert coordinator.wait(timeout=20) == INTERRUPTED, logs(tmp_path)
        assert len(replies) == 1 and replies[0] is not None, replies
        batch = m.decode(replies[0], m.JobBatch)
        assert batch.jobs == []
        assert [(a["job_id"], a["status"]) for a in batch.acks] == [(jobs[0].job_id, "folded")]
    finally:
        assert stop(coordinator) == INTERRUPTED, logs(tmp_path)


def test_table_and_monitor_over_the_bus(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    coordinator = start_coordinator(campaign, tmp_path, "--serve")
    worker = start_worker(port, tmp_path, "w0", "--slots", "2")
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        wait_for(lambda: len(association(tmp_path / "farm.db")) == 2, 90, "the campaign's end")
        out = cornerfarm_output("table", "--connect", endpoint, "--format", "json")
        rows = {r["cluster"]: r["formation"] for r in json.loads(out)["rows"]}
        assert rows == EXPECTED
        state = json.loads(cornerfarm_output("monitor", "--connect", endpoint, "--once", "--json"))
        assert state["summary"]["finished"] is True
        assert set(state["clusters"]) == {"A", "B"}
        assert state["workers"]["w0"]["state"] == "running"
        bus = BusConfig(mode="client", connect=(endpoint,))
        with open_session(bus) as session:
            (known,) = list(session.get("cornerfarm/select?team=a1", timeout=10))
            assert json.loads(reply_payload(known))["formation"] == "F2"
            (unknown,) = list(session.get("cornerfarm/select?team=nobody", timeout=10))
            assert unknown.err is not None
            assert "SelectionError" in unknown.err.payload.to_bytes().decode()
            seen = json.dumps({"team": "nobody", "corners": [[[40.0, -3.0]] * 11]})
            (placed,) = list(session.get("cornerfarm/select", payload=seen, timeout=10))
            assert "no cluster has a member with a stored defence" in _error(placed)
            for bad, why in [
                ({"team": "x", "corners": [[[99.0, 0.0]]]}, "Expected `float` <= 60.0"),
                ({"team": "x" * 129}, "Expected `str` of length <= 128"),
                ({"team": "x", "extra": 1}, "unknown field `extra`"),
            ]:
                (refused,) = list(session.get("cornerfarm/select", payload=json.dumps(bad)))
                assert _error(refused).startswith("rejected: ") and why in _error(refused)
            (garbage,) = list(session.get("cornerfarm/select", payload=b"\xff{", timeout=10))
            assert "select query is not JSON" in _error(garbage)
        assert coordinator.poll() is None
        store = Store.read_only(tmp_path / "farm.db")
        try:
            assert store.rejection_count() >= 4
        finally:
            store.close()
        csv_text = cornerfarm_output("table", "--db", str(tmp_path / "farm.db"), "--format", "csv")
        assert csv_text.splitlines()[0].startswith("cluster,formation,mean,hdi_lo")
    finally:
        stop(worker)
        stop(coordinator)


def _error(reply: zenoh.Reply) -> str:
    assert reply.err is not None, "expected an error reply"
    return reply.err.payload.to_bytes().decode()


def cornerfarm_output(*args: str) -> str:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("workers", [4])
def test_demo_finishes_with_the_papers_association(tmp_path: Path, workers: int) -> None:
    out = cornerfarm_output(
        "demo", "--quiet", "--workers", str(workers), "--db", str(tmp_path / "demo.db")
    )
    rows = {line.split()[0]: line.split()[1] for line in out.splitlines()[1:4]}
    assert rows == {"1": "F2", "2": "F3", "3": "F1"}, out
    # The paper's cluster validation (its Table 2): the two teams whose own best
    # formation differs from their cluster's.
    per_team = json.loads(
        cornerfarm_output(
            "table", "--db", str(tmp_path / "demo.db"), "--per-team", "--format", "json"
        )
    )
    found = {(r["team"], r["selected"], r["best"]) for r in per_team["rows"]}
    assert found == {("Ri-one_A_2015", "F2", "F1"), ("A_TSU_BI-2014", "F3", "F2")}


def test_short_games_are_prefetched_and_nothing_in_hand_is_lost(tmp_path: Path) -> None:
    """Zero-length games: a one-slot worker keeps more jobs leased than it has slots.
    SIGKILLed, its whole hand goes back to the queue; SIGTERMed, it plays its hand out
    and delivers every result before it exits."""
    port = free_port()
    even = {"a1": {"F1": 0.3, "F2": 0.3}, "b1": {"F1": 0.3, "F2": 0.3}}
    decision = {"rule": "glr", "allocation": "top-two", "max_games": 100_000}
    campaign = write_campaign(tmp_path, port, rates=even, decision=decision)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    leased_to = "SELECT COUNT(*) FROM jobs WHERE state = 'leased' AND worker = ?"
    try:
        victim = start_worker(port, tmp_path, "victim", "--slots", "1")
        wait_for(lambda: (db_value(db, leased_to, ("victim",)) or 0) > 1, 30, "a prefetch")
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait()
        wait_for(lambda: db_value(db, leased_to, ("victim",)) == 0, 15, "the hand re-queued")

        drained = start_worker(port, tmp_path, "drained", "--slots", "1")
        wait_for(lambda: (db_value(db, leased_to, ("drained",)) or 0) > 1, 30, "a prefetch")
        assert stop(drained, signal.SIGTERM, timeout=30) == 0, logs(tmp_path)
        assert db_value(db, leased_to, ("drained",)) == 0, "a leased job was not delivered"
        assert _spooled(tmp_path / "spool-drained.db") == 0
        assert ledger_matches_posteriors(db)
        played = db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker = 'drained'")
        assert played and played > 9
    finally:
        stop(coordinator)


def _spooled(path: Path) -> int:
    conn = sqlite3.connect(path)
    try:
        return int(conn.execute("SELECT COUNT(*) FROM results").fetchone()[0])
    finally:
        conn.close()


def test_a_cluster_whose_games_always_fail_ends_blocked(tmp_path: Path) -> None:
    """Every game against b1 fails (its team crashes): cluster B ends 'blocked', the rest
    of the campaign is decided, and the coordinator exits 0 instead of running forever."""
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    body = yaml.safe_load(campaign.read_text())
    for opponent in body["opponents"]:
        if opponent["name"] == "b1":
            opponent["fail_rate"] = 1.0
    campaign.write_text(yaml.safe_dump(body, sort_keys=False))
    run_to_the_end(campaign, tmp_path, port)
    db = tmp_path / "farm.db"
    reasons = dict(sqlite3.connect(db).execute("SELECT cluster, reason FROM association"))
    assert reasons == {"A": "decided", "B": "blocked"}
    assert association(db)["A"] == "F2"
    flagged = db_value(db, "SELECT COUNT(*) FROM flagged WHERE cluster = 'B'")
    assert flagged == 2  # F1 and F2 against b1
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE opponent = 'b1'") == 0
    assert ledger_matches_posteriors(db)


def test_a_poisoned_result_in_a_spool_is_refused_once_and_dropped(tmp_path: Path) -> None:
    """A spooled result the store cannot keep (its provenance holds NaN), waiting in a
    worker's spool across a coordinator restart: the coordinator refuses it for good,
    the worker drops it and says so, and it is never sent again, not after another
    restart either. The campaign ends as usual."""
    port = free_port()
    campaign = write_campaign(tmp_path, port)
    db = tmp_path / "farm.db"
    assert stop(start_coordinator(campaign, tmp_path)) == INTERRUPTED  # jobs exist, unplayed
    job = m.Job("j0000000", 1, "farmtest", "A", "F1", "a1", 1, 37, ["goal"], "synthetic", 30.0)
    poisoned = msgspec.structs.replace(result_for(job, "w0"), provenance={"x": float("nan")})
    spool = Spool(tmp_path / "spool-w0.db")
    spool.put(poisoned)
    spool.close()
    worker = start_worker(port, tmp_path, "w0", "--slots", "2", "--exit-when-done")
    coordinator = start_coordinator(campaign, tmp_path)
    refused = "SELECT COUNT(*) FROM rejections WHERE reason LIKE 'job j0000000 attempt 1:%'"
    try:
        wait_for(
            lambda: "dropped from the spool" in (tmp_path / "w0.log").read_text(),
            30,
            "the worker to drop the poisoned result",
        )
        assert db_value(db, refused) == 1
        assert stop(coordinator) == INTERRUPTED
        coordinator = start_coordinator(campaign, tmp_path)  # a restart: nothing re-sent
        assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
        assert worker.wait(timeout=60) == 0, logs(tmp_path)
    finally:
        for process in (coordinator, worker):
            if process.poll() is None:
                stop(process)
    assert db_value(db, refused) == 1
    assert (tmp_path / "w0.log").read_text().count("dropped from the spool") == 1
    assert _spooled(tmp_path / "spool-w0.db") == 0
    assert association(db) == EXPECTED and ledger_matches_posteriors(db)
