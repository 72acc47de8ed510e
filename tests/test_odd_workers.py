"""Odd workers: the check's statistics, the coordinator's flags on its topics and table,
and `exclude-worker`, which takes a worker's results out and lets the planner decide
again from what is left."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from cornerfarm.cli.progress_state import file_progress
from cornerfarm.common import messages as m
from cornerfarm.common import progress as topics
from cornerfarm.common.keys import Keys
from cornerfarm.common.stats.odd_workers import Pairing, flagged, prefix, threshold
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.dblock import sole_writer
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.table import association_table

from .test_engine import engine_for

P = Pairing("A", "F1", "a1")


def _games(rng: np.random.Generator, rates: dict[str, float], rounds: int) -> list:
    return [
        (worker, 37, int(rng.binomial(37, rate)))
        for _ in range(rounds)
        for worker, rate in rates.items()
    ]


def test_the_threshold_pays_for_both_sides_every_pairing_and_the_workers() -> None:
    assert threshold(0.01, 9, 4, 16) == pytest.approx(math.log(2 * 9 * 16 / 0.01))
    assert threshold(0.01, 9, 40, 16) == pytest.approx(math.log(2 * 9 * 40 / 0.01))
    with pytest.raises(ValueError, match="alpha must be strictly between 0 and 1"):
        threshold(1.0, 9, 4, 16)


def test_games_are_read_up_to_the_first_not_yet_folded() -> None:
    games = [("w1", 37, 3), ("w2", 37, 4), (None, 0, 0), ("w1", 37, 30)]
    assert prefix(games) == [("w1", 37, 3), ("w2", 37, 4)]


def test_a_worker_whose_rate_differs_from_every_other_is_flagged() -> None:
    rng = np.random.default_rng(3)
    games = _games(rng, {"w0": 0.45, "w1": 0.25, "w2": 0.25, "w3": 0.25}, 40)
    (flag,) = flagged({P: games}, 0.01, 16, total_pairings=9)
    assert flag.worker == "w0" and flag.pairing == P and flag.direction == "higher"
    assert flag.log_evidence >= flag.threshold == pytest.approx(threshold(0.01, 9, 4, 16))
    assert flag.rate > 0.35 and flag.others_rate < 0.32 and flag.games == 40
    body = flag.to_json()
    assert set(body) == {
        "worker", "cluster", "formation", "opponent", "games", "rate", "others_rate",
        "log_evidence", "threshold", "direction",
    }  # fmt: skip
    sample = {"worker": "w0", "odd": [body]}
    assert topics.checked(sample, topics.WorkerProgress) == sample  # the dashboards take it


def test_an_honest_worker_is_not_flagged_for_differing_from_an_odd_one() -> None:
    """On a pairing of rate .005, one worker at .4: pooled, the others' rate would make
    every honest worker look low; each honest one plays like the other honest ones."""
    rng = np.random.default_rng(5)
    games = _games(rng, {"w0": 0.4, "w1": 0.005, "w2": 0.005, "w3": 0.005}, 30)
    assert [f.worker for f in flagged({P: games}, 0.01, 16, 9)] == ["w0"]


def test_with_two_workers_on_a_pairing_both_are_flagged_when_they_differ() -> None:
    rng = np.random.default_rng(7)
    games = _games(rng, {"w0": 0.5, "w1": 0.2}, 40)
    assert sorted(f.worker for f in flagged({P: games}, 0.01, 16, 9)) == ["w0", "w1"]


def test_honest_workers_are_rarely_flagged() -> None:
    """200 campaigns of 4 honest workers on 3 pairings, 60 games each per pairing and
    worker, checked after every round: the theorem allows a flag in at most 1% of them
    (alpha = 0.01); at most 2% (4 campaigns) pass here, whatever the seed."""
    rng = np.random.default_rng(11)
    with_flag = 0
    pairings = [Pairing("A", f"F{i}", "a") for i in range(3)]
    for _ in range(200):
        games = {p: _games(rng, dict.fromkeys(("w0", "w1", "w2", "w3"), r), 60)
                 for p, r in zip(pairings, (0.05, 0.25, 0.45), strict=True)}  # fmt: skip
        # every prefix of rounds, as a coordinator checking once a round would see them
        seen = any(
            flagged({p: g[: 4 * r] for p, g in games.items()}, 0.01, 16, 3) for r in range(4, 61, 4)
        )
        with_flag += seen
    assert with_flag <= 4


def _farm(tmp_path: Path, odd_rate: float | None = 0.45) -> Engine:
    """An engine whose four workers take turns; w0 plays every game at `odd_rate`."""
    engine = engine_for(
        tmp_path,
        rates={"a1": {"F1": 0.25, "F2": 0.27}, "b1": {"F1": 0.26, "F2": 0.24}},
        decision={"block_games": 40, "max_games": 400},
    )
    rng = np.random.default_rng(1)
    now = 1.0
    workers = ["w0", "w1", "w2", "w3"]
    for turn in range(70):
        with engine.store.transaction():
            for worker in workers[turn % 4 :] + workers[: turn % 4]:  # every pairing's games
                for job in engine.lease_jobs(worker, 1, ["synthetic"], now):  # to all four
                    rate = odd_rate if worker == "w0" and odd_rate else job.params["true_rate"]
                    k = int(rng.binomial(37, rate))
                    result = m.result_of(
                        job, ok=True, n=37, k=k, outcomes={"goal": k, "captured": 37 - k},
                        worker=worker,
                    )  # fmt: skip
                    assert engine.accept_result(result, now).status == m.AckStatus.FOLDED
            engine.replan_dirty(now)
        now += 1.0
    return engine


def test_the_coordinator_shows_an_odd_worker_on_its_topics_and_in_its_table(
    tmp_path: Path, caplog
) -> None:
    engine = _farm(tmp_path)
    with caplog.at_level("WARNING"):
        new = engine.odd.refresh(engine.store)
    assert {f.worker for f in new} == {"w0"} and "odd worker w0 on" in caplog.text
    assert "exclude-worker w0" in caplog.text
    summary = progress.summary(engine, 100.0, 4)
    assert summary["odd_workers"] == ["w0"]
    state = {"summary": None, "clusters": {}, "workers": {}}
    for key, body in progress.items(engine, Keys(), 100.0):
        assert file_progress(state, key, json.loads(json.dumps(body)), Keys()), key
    assert state["workers"]["w0"]["odd"] and not state["workers"]["w1"]["odd"]
    table = association_table(engine.store)  # checked again on the database alone
    assert {row["worker"] for row in table["odd_workers"]} == {"w0"}
    assert engine.odd.refresh(engine.store) == []  # said once


def test_excluding_a_worker_takes_its_results_out_and_the_planner_decides_again(
    tmp_path: Path,
) -> None:
    engine = _farm(tmp_path)
    store, campaign = engine.store, engine.campaign
    before = store.posteriors()
    mine = store.conn.execute(
        "SELECT cluster, formation, COUNT(*), SUM(n), SUM(k) FROM ledger WHERE worker = 'w0'"
        " GROUP BY cluster, formation"
    ).fetchall()
    with store.transaction():
        games, clusters, _ = store.exclude_worker("w0", "odd", 50.0)
    assert games == sum(row[2] for row in mine) > 0 and clusters == ["A", "B"]
    after = store.posteriors()
    for cluster, formation, g, n, k in mine:
        was = before[(cluster, formation)]
        assert after[(cluster, formation)] == (was[0] - g, was[1] - n, was[2] - k)
    assert store.ledger_sums() == {key: v for key, v in after.items() if v[0] > 0}
    assert len(store.ledger()) == sum(v[0] for v in before.values())  # kept, marked
    assert all(e.excluded == (e.worker == "w0") for e in store.ledger())
    assert store.decided("A") == [] and store.association() == []
    # The coordinator resumes: w0 gets no more games, and its late results are refused.
    again = Engine(campaign, store)
    assert "excluded" in again.gate.refusal("w0") and again.gate.refusal("w1") == ""
    with store.transaction():
        again.resume_leases(60.0)
        again.replan_all(60.0)
    (job,) = again.lease_jobs("w1", 1, ["synthetic"], 61.0) or [None]
    assert job is not None
    late = msgspec.structs.replace(
        m.result_of(job, ok=True, n=37, k=1, outcomes={"goal": 1, "captured": 36}, worker="w1"),
        worker="w0",
    )
    with store.transaction():
        assert again.accept_result(late, 62.0).status == m.AckStatus.REJECTED
    assert association_table(store)["excluded_workers"] == {"w0": "odd"}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_exclude_worker_on_the_command_line(tmp_path: Path) -> None:
    engine = _farm(tmp_path)
    db = engine.store.path
    engine.store.close()
    unknown = _cli("exclude-worker", "nobody", "--db", str(db))
    assert unknown.returncode == 5
    assert "no result of worker 'nobody'" in unknown.stderr and "w0, w1, w2, w3" in unknown.stderr
    with sole_writer(db, "a test"):  # as a running coordinator holds it
        busy = _cli("exclude-worker", "w0", "--db", str(db))
    assert busy.returncode == 6 and "is in use: a coordinator" in busy.stderr
    done = _cli("exclude-worker", "w0", "--db", str(db), "--reason", "slow host")
    assert done.returncode == 0, done.stderr
    assert (
        "results out of the posteriors" in done.stderr and "clusters decided again" in done.stderr
    )
    twice = _cli("exclude-worker", "w0", "--db", str(db))
    assert twice.returncode == 0 and "excluded already" in twice.stderr
    missing = _cli("exclude-worker", "w0", "--db", str(tmp_path / "none.db"))
    assert missing.returncode == 6 and "no such campaign database" in missing.stderr
    store = Store.read_only(db)
    try:
        assert store.excluded_workers() == {"w0": "slow host"}
    finally:
        store.close()
