"""Decided pairs stop costing games: the games nobody needs any more are stopped where they
run, and their jobs are cancelled, not re-issued (real Zenoh sessions, real processes)."""

from __future__ import annotations

import queue
import time
from pathlib import Path

import msgspec
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.keys import Keys
from cornerfarm.worker.stops import STOPPED_REASON, StopOrders

from .farmkit import (
    JobsAnswerer,
    ask,
    association,
    db_value,
    free_port,
    ledger_matches_posteriors,
    result_for,
    start_coordinator,
    start_worker,
    stop,
    wait_for,
    write_campaign,
)

KEYS = Keys()


def _lease(session: zenoh.Session, count: int) -> list[m.Job]:
    """Ask as worker `tester` until `count` jobs of both formations are leased to it."""
    jobs: list[m.Job] = []
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        request = m.encode(m.JobRequest("tester", count, ["synthetic"], hold=False))
        for body in ask(session, KEYS.jobs("tester"), request):
            assert body is not None
            jobs += [m.job_from_dict(j) for j in m.decode(body, m.JobBatch).jobs]
        if len(jobs) >= count and {j.formation for j in jobs} == {"F1", "F2"}:
            return jobs
        time.sleep(0.2)
    raise AssertionError(f"only {len(jobs)} jobs leased: {[j.formation for j in jobs]}")


def _ack(session: zenoh.Session, result: m.Result) -> m.Ack:
    (reply,) = ask(session, KEYS.results(result.worker), m.encode(result))
    assert reply is not None
    return m.decode(reply, m.Ack)


def _stopped(job: m.Job) -> m.Result:
    return m.result_of(
        job, ok=False, n=0, k=0, outcomes={}, worker="tester", reason=STOPPED_REASON, stopped=True
    )


def test_a_decided_clusters_leased_games_are_named_stopped_and_cancelled(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(
        tmp_path,
        port,
        rates={"a1": {"F1": 0.95, "F2": 0.02}},
        decision={"allocation": "top-two"},
    )
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(campaign, tmp_path)
    heard: queue.Queue[bytes] = queue.Queue()
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:
            token = session.liveliness().declare_token(KEYS.worker_token("tester"))
            session.declare_subscriber(KEYS.stop, lambda s: heard.put(s.payload.to_bytes()))
            jobs = _lease(session, 4)
            f1 = next(j for j in jobs if j.formation == "F1")
            f2 = next(j for j in jobs if j.formation == "F2")
            rest = [j for j in jobs if j not in (f1, f2)]
            assert heard.empty()  # nothing decided: every game is still needed
            assert _ack(session, result_for(f1, "tester", k=36)).status == "folded"
            assert _ack(session, result_for(f2, "tester", k=0)).status == "folded"
            wait_for(lambda: association(db) == {"A": "F1"}, 10, "the cluster's association")

            named = {tuple(pair) for pair in m.decode(heard.get(timeout=5), m.StopGames).jobs}
            assert named == {(j.job_id, j.attempt) for j in rest}
            # stopped: cancelled, neither retried nor a failure of its pairing
            assert _ack(session, _stopped(rest[0])).status == "cancelled"
            assert _ack(session, _stopped(rest[0])).status == "cancelled"  # sent again
            state = "SELECT state || ' ' || failures FROM jobs WHERE job_id = ?"
            assert db_value(db, state, (rest[0].job_id,)) == "cancelled 0"
            # a game that ended before the stop reached its worker still counts
            assert _ack(session, result_for(rest[1], "tester", k=30)).status == "folded"
            named = {tuple(pair) for pair in m.decode(heard.get(timeout=5), m.StopGames).jobs}
            assert named <= {(j.job_id, j.attempt) for j in rest[2:]}
            token.undeclare()
        # its worker gone, a game nobody needs is cancelled instead of re-issued
        live = "SELECT COUNT(*) FROM jobs WHERE state IN ('queued', 'leased')"
        wait_for(lambda: db_value(db, live) == 0, 30, "no job queued or leased")
        assert coordinator.wait(timeout=60) == 0
        assert db_value(db, "SELECT MAX(attempt) FROM jobs WHERE state = 'cancelled'") == 1
        assert db_value(db, "SELECT COUNT(*) FROM ledger") == 3
        assert ledger_matches_posteriors(db)
    finally:
        if coordinator.poll() is None:
            stop(coordinator)


def test_a_worker_stops_the_game_it_is_told_nobody_needs(tmp_path: Path) -> None:
    """The test plays the coordinator: it leases a 60-second game to a real worker, says
    on the stop key first junk and then that nobody needs the game, and waits for the
    worker's stopped result."""
    port = free_port()
    job = m.Job(
        job_id="j0000001", attempt=1, campaign="stoptest", cluster="A", formation="F1",
        opponent="a1", seed=3, corner_kicks=37, success=["goal"], backend="synthetic",
        lease_s=120.0, params={"true_rate": 0.5, "duration_s": 60.0},
    )  # fmt: skip
    coordinator = JobsAnswerer([job], m.AckStatus.CANCELLED)
    results = coordinator.results
    endpoint = f"tcp/127.0.0.1:{port}"
    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        router.declare_queryable(KEYS.jobs("*"), coordinator)
        worker = start_worker(port, tmp_path, "w", "--slots", "1")
        try:
            wait_for(lambda: "slot 0 plays j0000001" in (tmp_path / "w.log").read_text(), 30,
                     "the worker playing the game")  # fmt: skip
            for junk in (b"\xc1 junk", m.encode(m.LeaseRenewal("x", [("j0000001", 1)])),
                         b"\x00" * 70_000):  # fmt: skip
                router.put(KEYS.stop, junk)
            others = [("j0000009", 1), ("j0000001", 2)]
            router.put(KEYS.stop, m.encode(m.StopGames(campaign="stoptest", jobs=others)))
            other_campaign = m.StopGames(campaign="another", jobs=[("j0000001", 1)])
            router.put(KEYS.stop, m.encode(other_campaign))
            time.sleep(1.0)
            assert results.empty() and worker.poll() is None  # junk, others' games: ignored
            told = time.monotonic()
            router.put(
                KEYS.stop, m.encode(m.StopGames(campaign="stoptest", jobs=[("j0000001", 1)]))
            )
            result = results.get(timeout=10)
            assert time.monotonic() - told < 3.0
            assert (result.job_id, result.attempt, result.ok, result.stopped) == (
                "j0000001", 1, False, True,
            )  # fmt: skip
            assert result.reason == STOPPED_REASON
            log = (tmp_path / "w.log").read_text()
            assert "refused a message on the stop key" in log
            assert worker.poll() is None
        finally:
            stop(worker)


def test_stop_orders_refuse_junk_and_name_each_game_once() -> None:
    orders = StopOrders()
    assert orders.named(b"\xc1") == [] and orders.named(70_000) == []
    good = m.encode(m.StopGames(campaign="c", jobs=[("j1", 1)]))
    junk = {"type": "stop-games", "campaign": "c", "jobs": [["j1", 0]]}
    assert orders.named(msgspec.msgpack.encode(junk)) == []
    assert orders.refused == 3
    assert orders.named(good) == [("c", "j1", 1)]
    orders.stopping.add(("j1", 1))
    assert orders.was_stopped(("j1", 1)) and not orders.was_stopped(("j1", 1))
