"""Well-typed messages with absurd values: refused and counted, never folded, never fatal.

A real coordinator process (or, for the containment test, a coordinator node in this
process) on real Zenoh over loopback, with a real SQLite store.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import msgspec
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session, reply_payload
from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.admission import Refusal, checked_provenance
from cornerfarm.coordinator.node import CoordinatorNode, CoordinatorOptions
from cornerfarm.coordinator.service import open_store

from .farmkit import (
    INTERRUPTED,
    ask,
    db_value,
    free_port,
    ledger_matches_posteriors,
    result_for,
    start_coordinator,
    stop,
    write_campaign,
)


def _lease_one(session: zenoh.Session, keys: Keys, worker: str) -> m.Job:
    (body,) = ask(session, keys.jobs(worker), m.encode(m.JobRequest(worker, 1, ["synthetic"])))
    assert body is not None
    return m.job_from_dict(m.decode(body, m.JobBatch).jobs[0])


def _ack(session: zenoh.Session, keys: Keys, result: m.Result) -> m.Ack:
    (reply,) = ask(session, keys.results(result.worker), m.encode(result))
    assert reply is not None
    return m.decode(reply, m.Ack)


def test_out_of_range_values_are_refused_and_the_coordinator_goes_on(tmp_path: Path) -> None:
    port = free_port()
    games = {"corner_kicks": 37, "retry_limit": 1000}  # no pairing is settled meanwhile
    campaign = write_campaign(tmp_path, port, extra={"games": games})
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    keys = Keys()
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:
            token = session.liveliness().declare_token(keys.worker_token("tester"))
            for slots in (2**62, 2**63 + 5, -1, 4097):
                request = m.encode(m.JobRequest("tester", slots, ["synthetic"]))
                assert ask(session, keys.jobs("tester"), request) == [None], slots
            many = m.encode(m.JobRequest("tester", 1, ["synthetic"] * 17))
            assert ask(session, keys.jobs("tester"), many) == [None]
            absurd = {
                "n far beyond the job": dict(n=2**63 - 1),
                "n one beyond the job": dict(n=38, k=9),
                "negative outcome": dict(outcomes={"goal": -1}),
                "more outcomes than kicks": dict(outcomes={"goal": 38}),
                "k not the successes": dict(k=10),
                "a cluster name too long": dict(cluster="x" * 200),
                "provenance not JSON": dict(provenance={"raw": b"\x00"}),
                "provenance too big": dict(provenance={"x": "y" * 600_000}),
                "provenance NaN": dict(provenance={"x": float("nan")}),
            }
            # The lease holder's own result for the attempt in force, impossible: refused,
            # and its game counted as failed (the job is queued again), alone and inside
            # a job request alike. A result for a job it no longer holds: refused.
            for carried in (False, True):
                for what, change in absurd.items():
                    job = _lease_one(session, keys, "tester")
                    bad = msgspec.structs.replace(result_for(job, "tester"), **change)
                    if carried:
                        inside = m.JobRequest("tester", 0, ["synthetic"], results=[m.to_dict(bad)])
                        (body,) = ask(session, keys.jobs("tester"), m.encode(inside))
                        (entry,) = m.decode(body, m.JobBatch).acks
                        answer = m.ack_from_dict(entry)
                    else:
                        answer = _ack(session, keys, bad)
                    assert answer.status == m.AckStatus.RETRY, (what, answer)
                    assert "result refused" in answer.reason and len(answer.reason) <= m.MAX_TEXT
                    assert _ack(session, keys, bad).status == m.AckStatus.REJECTED, what
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 0
            job = _lease_one(session, keys, "tester")
            assert _ack(session, keys, result_for(job, "tester")).status == m.AckStatus.FOLDED
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 1
            # Every refusal counts, although past 20 a minute they are stored as a summary.
            (reply,) = list(session.get(keys.progress_summary, timeout=10))
            assert json.loads(reply_payload(reply))["rejected"] == 5 + 4 * len(absurd)
            token.undeclare()
        assert ledger_matches_posteriors(db)
        assert coordinator.poll() is None
    finally:
        assert stop(coordinator) == INTERRUPTED


def _refusal(result: m.Result) -> str | None:
    checked = checked_provenance(result, 37, ("goal",))
    return checked.reason if isinstance(checked, Refusal) else None


def test_checked_provenance_names_each_bound() -> None:
    job = m.Job("j1", 1, "c", "A", "F1", "a1", 3, 37, ["goal"], "synthetic", 30.0)
    good = result_for(job, "w")
    assert _refusal(good) is None
    assert checked_provenance(good, 37, ("goal",)) == "{}"  # the JSON the ledger stores
    assert "stages 37 corner kicks" in (_refusal(msgspec.structs.replace(good, n=40)) or "")
    assert "n=37, k=38" in (_refusal(msgspec.structs.replace(good, k=38)) or "")
    assert "do not add up to n=37" in (
        _refusal(msgspec.structs.replace(good, outcomes={"goal": 9, "out": 29})) or ""
    )
    wrong_k = msgspec.structs.replace(good, k=good.k + 1)
    assert f"the outcomes {good.outcomes} hold {good.k} successes" in (_refusal(wrong_k) or "")
    strange = msgspec.structs.replace(good, outcomes={"goal": good.k, "zzz": 37 - good.k})
    known = frozenset({"goal", "captured"})
    refusal = checked_provenance(strange, 37, ("goal",), known)
    assert isinstance(refusal, Refusal) and "['zzz'] are not outcomes" in refusal.reason
    assert checked_provenance(good, 37, ("goal",), known) == "{}"


def test_an_event_that_fails_is_undone_alone_and_refused(tmp_path: Path, monkeypatch) -> None:
    """Whatever raises while one result is folded undoes that result's writes only; the
    worker gets a final REJECTED ack (it drops the result), and the node goes on."""
    port = free_port()
    campaign = load_campaign(write_campaign(tmp_path, port))
    store = open_store(campaign, tmp_path / "farm.db")
    endpoint = f"tcp/127.0.0.1:{port}"
    node = CoordinatorNode(
        campaign, store, BusConfig(mode="router", listen=(endpoint,)), CoordinatorOptions()
    )
    fold = store.fold

    def fold_then_fail(job, n, k, outcomes, worker, provenance, now):  # fault injection
        fold(job, n, k, outcomes, worker, provenance, now)
        if "poison" in provenance:  # the JSON text the ledger stores
            raise OverflowError("Python int too large to convert to SQLite INTEGER")

    monkeypatch.setattr(store, "fold", fold_then_fail)
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    assert node.ready.wait(30)
    keys = Keys()
    try:
        with open_session(BusConfig(mode="client", connect=(endpoint,))) as session:
            first = _lease_one(session, keys, "tester")
            second = _lease_one(session, keys, "tester")
            poisoned = msgspec.structs.replace(
                result_for(first, "tester"), provenance={"poison": 1}
            )
            answer = _ack(session, keys, poisoned)
            assert answer.status == m.AckStatus.REJECTED
            assert "could not be folded: OverflowError" in answer.reason
            assert _ack(session, keys, result_for(second, "tester")).status == m.AckStatus.FOLDED
            # The poisoned fold left nothing behind: only the second game is in the books.
            assert db_value(tmp_path / "farm.db", "SELECT job_id FROM ledger") == second.job_id
            assert store.jobs.counts.by_state["done"] == 1
            summary = progress.summary(node.engine, 0.0, 0)
            assert summary["games_done"] == 1 and summary["rejected"] == 1
    finally:
        node.stop()
        thread.join(30)
    assert not thread.is_alive()
    assert ledger_matches_posteriors(tmp_path / "farm.db")
