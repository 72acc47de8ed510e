"""The coordinator's bookkeeping without the bus: leases, folds, retries, validation games.

The tests play the workers' part themselves against a real SQLite store, with time as
an argument, so leases can expire without waiting.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cornerfarm.common import messages as m
from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.coordinator import progress
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.store import Store

from .farmkit import write_campaign


def engine_for(tmp_path: Path, **campaign_options: object) -> Engine:
    campaign = load_campaign(write_campaign(tmp_path, 7447, **campaign_options))
    store = Store.create_or_resume(tmp_path / "e.db", campaign)
    engine = Engine(campaign, store)
    with store.transaction():
        engine.replan_all(0.0)
    return engine


def play(job: m.Job, worker: str = "w", ok: bool = True, reason: str = "") -> m.Result:
    """The synthetic game's result for a job (successes from its seed)."""
    n = job.corner_kicks
    k = int(np.random.default_rng(job.seed).binomial(n, job.params["true_rate"])) if ok else 0
    return m.result_of(
        job,
        ok=ok,
        n=n if ok else 0,
        k=k,
        outcomes={"goal": k, "captured": n - k} if ok else {},
        worker=worker,
        reason=reason,
    )


def run_to_end(engine: Engine, now: float = 1.0, limit: int = 10_000, slots: int = 8) -> float:
    """Lease and fold until the campaign is finished; returns the clock."""
    for _ in range(limit):
        if engine.finished:
            return now
        with engine.store.transaction():
            jobs = engine.lease_jobs("w", slots, ["synthetic"], now)
            for job in jobs:
                assert engine.accept_result(play(job), now).status == "folded"
            engine.replan_dirty(now)
        now += 1.0
    raise AssertionError("campaign did not finish")


def test_campaign_finishes_with_clear_winners(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    run_to_end(engine)
    assert {r.cluster: r.formation for r in engine.store.association()} == {"A": "F2", "B": "F1"}
    assert engine.store.ledger_sums() == {
        k: v for k, v in engine.store.posteriors().items() if v[0] > 0
    }


def test_failed_games_are_retried_then_flagged(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, extra={"games": {"corner_kicks": 37, "retry_limit": 2}})
    with engine.store.transaction():
        (job,) = engine.lease_jobs("w", 1, ["synthetic"], 1.0)
        ack = engine.accept_result(play(job, ok=False, reason="a player left"), 1.0)
    assert ack.status == "retry-scheduled"
    with engine.store.transaction():
        (again,) = engine.lease_jobs("w", 1, ["synthetic"], 2.0)
        assert (again.job_id, again.attempt) == (job.job_id, 2)
        ack = engine.accept_result(play(again, ok=False, reason="a player left"), 2.0)
    assert ack.status == "failed"
    assert engine.store.flagged() == [(job.cluster, job.formation, job.opponent, "a player left")]
    assert engine.store.jobs.job(job.job_id).state == "failed"


def test_expired_lease_is_reissued_and_the_late_result_refused(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, lease_s=10.0)
    with engine.store.transaction():
        (job,) = engine.lease_jobs("slow", 1, ["synthetic"], 0.0)
        assert engine.expire_leases(5.0) == []
        assert engine.expire_leases(11.0) == [job.job_id]
        (again,) = engine.lease_jobs("fast", 1, ["synthetic"], 11.0)
        assert again.job_id == job.job_id and again.attempt == 2
        late = engine.accept_result(play(job, worker="slow"), 12.0)
        assert late.status == "rejected" and "stale attempt" in late.reason
        assert engine.accept_result(play(again, worker="fast"), 12.0).status == "folded"
    assert engine.store.ledger()[0].worker == "fast"


def test_the_startup_grace_takes_back_only_leases_held_over_a_restart(tmp_path: Path) -> None:
    """At the grace's end, a lease the previous run left to a worker that has not come
    back is re-issued; one granted in this run stands even if its worker's liveliness
    token has not reached the coordinator yet (it may come after the first request)."""
    engine = engine_for(tmp_path, lease_s=600.0)
    with engine.store.transaction():
        (old,) = engine.lease_jobs("gone", 1, ["synthetic"], 0.0)
        assert engine.resume_leases(100.0) == 1  # the coordinator restarted
        (new,) = engine.lease_jobs("early", 1, ["synthetic"], 101.0)
        assert engine.expire_leases(103.0, alive=set()) == [old.job_id]
        assert engine.store.jobs.job(new.job_id).state == "leased"
        assert engine.accept_result(play(new, worker="early"), 104.0).status == "folded"


def test_renewal_keeps_a_long_game_and_ignores_other_workers_jobs(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, lease_s=10.0)
    with engine.store.transaction():
        (mine,) = engine.lease_jobs("w1", 1, ["synthetic"], 0.0)
        (theirs,) = engine.lease_jobs("w2", 1, ["synthetic"], 0.0)
        claims = [(mine.job_id, mine.attempt), (theirs.job_id, theirs.attempt), ("x", 1)]
        assert engine.renew("w1", claims, 8.0) == 1
        assert engine.expire_leases(12.0) == [theirs.job_id]


def test_worker_lost_requeues_only_its_jobs(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        gone = engine.lease_jobs("gone", 2, ["synthetic"], 0.0)
        kept = engine.lease_jobs("kept", 1, ["synthetic"], 0.0)
        assert sorted(engine.worker_lost("gone", 1.0)) == sorted(j.job_id for j in gone)
    assert engine.store.jobs.job(kept[0].job_id).state == "leased"


@pytest.mark.parametrize("min_games", [3])
def test_per_team_validation_games_top_up_every_pair(tmp_path: Path, min_games: int) -> None:
    engine = engine_for(tmp_path, extra={"per_team": {"min_games": min_games}})
    run_to_end(engine)
    per_team = engine.store.per_team_sums()
    for opponent in engine.campaign.opponents:
        for formation in ("F1", "F2"):
            assert per_team[(opponent.cluster, opponent.name, formation)][0] >= min_games
    assert {r.cluster: r.formation for r in engine.store.association()} == {"A": "F2", "B": "F1"}
    games = {r.cluster: r.games for r in engine.store.association()}
    # the association keeps the games it was decided on; the validation games come after
    assert games["A"] < sum(v[0] for (c, _), v in engine.store.posteriors().items() if c == "A")


def test_a_job_for_another_backend_is_not_handed_out(tmp_path: Path) -> None:
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        assert engine.lease_jobs("w", 4, ["rcss"], 0.0) == []


def test_results_do_not_depend_on_timing(tmp_path: Path) -> None:
    """Seeds follow the pairing, not the order clusters asked for games in."""
    rates = {"a1": {"F1": 0.30, "F2": 0.40}, "b1": {"F1": 0.42, "F2": 0.30}}
    tables = []
    for slots in (1, 3, 8):
        directory = tmp_path / f"s{slots}"
        directory.mkdir()
        engine = engine_for(directory, rates=rates)
        run_to_end(engine, slots=slots)
        tables.append(
            [(r.cluster, r.formation, r.mean, r.games) for r in engine.store.association()]
        )
    assert tables[0] == tables[1] == tables[2]


def test_a_worker_shows_its_own_slots_not_its_prefetch(tmp_path: Path) -> None:
    """A one-slot worker with short games asks for nine jobs at once; the dashboard says
    one slot (what the worker reports), the queue is sized for the nine."""
    engine = engine_for(tmp_path)
    with engine.store.transaction():
        engine.lease_jobs("w", 9, ["synthetic"], 1.0)
    assert progress.worker_progress(engine, "w", True, 1.0)["slots"] == 9  # nothing reported yet
    engine.note_worker_state(m.WorkerStatus("w", m.WorkerState.RUNNING, 1), 1.0)
    engine.note_worker_state(m.WorkerStatus("stranger", m.WorkerState.RUNNING, 99), 1.0)
    assert progress.worker_progress(engine, "w", True, 1.0)["slots"] == 1
    assert progress.summary(engine, 1.0, 1)["slots"] == 1  # the stranger has no record
    assert engine.workers.total_asked() == 9


def _run_with_failures(engine: Engine, failing: set[tuple[str, str]], limit: int = 2000) -> list:
    """Lease and answer until the campaign ends; games of `failing` pairings always fail.
    Returns every job handed out."""
    handed: list[m.Job] = []
    now = 1.0
    for _ in range(limit):
        if engine.finished:
            return handed
        with engine.store.transaction():
            for job in engine.lease_jobs("w", 8, ["synthetic"], now):
                handed.append(job)
                ok = (job.formation, job.opponent) not in failing
                engine.accept_result(play(job, ok=ok, reason="" if ok else "player crashed"), now)
            engine.replan_dirty(now)
        now += 1.0
    raise AssertionError("campaign did not finish")


def test_a_pairing_that_always_fails_is_settled_and_the_campaign_ends(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, decision={"block_games": 2, "max_games": 200})
    handed = _run_with_failures(engine, {("F2", "a1")})
    flagged = engine.store.jobs.flagged_pairings("A")
    assert flagged == {("F2", "a1"): "player crashed"}
    # Issued until its first job failed retry_limit (3) times, then never again.
    a1_f2 = [j for j in handed if (j.formation, j.opponent) == ("F2", "a1")]
    assert len({j.job_id for j in a1_f2}) <= 3 and len(a1_f2) <= 9
    assert engine.store.jobs.failed_attempts("A")["F2"] == len(a1_f2)
    # F2 still plays a2 in cluster A, and wins there (the campaign's clear winner).
    assert {r.cluster: r.formation for r in engine.store.association()} == {"A": "F2", "B": "F1"}


def test_a_formation_failing_against_every_opponent_is_blocked(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, decision={"block_games": 2, "max_games": 200})
    _run_with_failures(engine, {("F2", "a1"), ("F2", "a2")})
    plan = engine.plans["A"]
    assert {f.formation: f.status for f in plan.formations}["F2"] == "blocked"
    association = {r.cluster: r for r in engine.store.association()}
    # F1 is the one formation left: it has beaten nobody, so A is blocked, naming F1.
    assert association["A"].formation == "F1" and association["A"].reason == "blocked"


def test_a_cluster_no_formation_can_play_ends_blocked(tmp_path: Path) -> None:
    engine = engine_for(tmp_path, decision={"block_games": 2, "max_games": 200})
    failing = {(f, "b1") for f in ("F1", "F2")}
    _run_with_failures(engine, failing)
    association = {r.cluster: r for r in engine.store.association()}
    assert association["B"].reason == "blocked" and association["B"].games == 0
    assert association["A"].formation == "F2"
    assert engine.finished


def test_failed_games_count_against_the_budget(tmp_path: Path) -> None:
    """A budget of 12 games: with one opponent of three failing, fewer games fold."""
    engine = engine_for(
        tmp_path,
        rates={"a1": {"F1": 0.3, "F2": 0.3}, "a2": {"F1": 0.3, "F2": 0.3}},
        decision={"block_games": 1, "max_games": 12, "mass": 0.999},
    )
    _run_with_failures(engine, {("F1", "a1")})
    failed = engine.store.jobs.failed_attempts("A").get("F1", 0)
    association = {r.cluster: r for r in engine.store.association()}["A"]
    assert association.reason == "budget reached"
    assert failed >= 3 and association.games + failed <= 12 + 2  # a round may finish
    assert engine.plans["A"].spent == association.games + failed  # what progress reads


def test_per_team_games_skip_a_settled_pairing(tmp_path: Path) -> None:
    engine = engine_for(
        tmp_path, decision={"block_games": 2, "max_games": 200}, extra={"per_team": True}
    )
    handed = _run_with_failures(engine, {("F1", "a2")})
    assert engine.finished
    after = [j for j in handed if (j.formation, j.opponent) == ("F1", "a2")]
    assert len(after) <= 3 * 3  # one job at most per retry, then settled
    sums = engine.store.per_team_sums()
    assert all(
        sums[("A", o, f)][0] >= 10
        for o in ("a1", "a2")
        for f in ("F1", "F2")
        if (f, o) != ("F1", "a2")
    )


def test_clusters_take_turns_on_a_farm_smaller_than_a_block(tmp_path: Path) -> None:
    """Blocks of 10 games per formation, two clusters, one slot: the first games of the
    farm alternate between the clusters instead of playing cluster A's 20 games first."""
    engine = engine_for(tmp_path, decision={"block_games": 10, "max_games": 200})
    order = []
    with engine.store.transaction():
        for step in range(6):
            (job,) = engine.lease_jobs("w", 1, ["synthetic"], 1.0 + step)
            order.append(job.cluster)
            assert engine.accept_result(play(job), 1.0 + step).status == "folded"
    assert order == ["A", "B", "A", "B", "A", "B"]


def test_a_lease_holders_impossible_results_settle_the_pairing(tmp_path: Path) -> None:
    """A worker whose every result is impossible (k is not its outcomes' successes): each
    is refused and counted as a failed game, so after retry_limit attempts the job is
    given up and its pairing flagged, instead of being played again forever."""
    engine = engine_for(tmp_path, decision={"block_games": 1, "max_games": 200})
    statuses = []
    with engine.store.transaction():
        for step in range(3):
            jobs = engine.lease_jobs("w", 1, ["synthetic"], 1.0 + step)
            first = jobs[0]
            bad = play(first)
            wrong = m.result_of(
                first, ok=True, n=bad.n, k=bad.k + 1, outcomes=bad.outcomes, worker="w"
            )
            statuses.append(engine.accept_result(wrong, 1.0 + step).status)
            if statuses[-1] != "retry-scheduled":
                break
    assert statuses[-1] == "failed" and set(statuses[:-1]) <= {"retry-scheduled"}
    assert engine.store.flagged() and engine.rejected == len(statuses)


def test_the_odds_rule_pairs_games_in_issue_order_whatever_order_they_fold_in(
    tmp_path: Path,
) -> None:
    engine = engine_for(tmp_path, decision={"rule": "odds", "allocation": "balanced"})
    f1: list[m.Job] = []
    for tick in range(1, 20):  # keep cluster A's F1 games in hand, fold all others
        with engine.store.transaction():
            for job in engine.lease_jobs("w", 8, ["synthetic"], float(tick)):
                if (job.cluster, job.formation) == ("A", "F1"):
                    f1.append(job)
                else:
                    engine.accept_result(play(job), float(tick))
            engine.replan_dirty(float(tick))
        if len(f1) >= 3:
            break
    assert len(f1) >= 3
    f1.sort(key=lambda j: j.job_id)  # job ids follow the issue order
    results = {j.job_id: play(j) for j in f1}
    with engine.store.transaction():  # the later game first: nothing is paired yet
        engine.accept_result(results[f1[-1].job_id], 30.0)
    assert engine.store.series("A").get("F1", ()) == ()
    with engine.store.transaction():
        for job in f1[:-1]:
            engine.accept_result(results[job.job_id], 31.0)
    series = engine.store.series("A")["F1"]
    assert series == tuple((r.n, r.k) for r in (results[j.job_id] for j in f1))


def test_a_campaign_on_the_odds_rule_finishes_on_the_same_answer_at_any_farm_size(
    tmp_path: Path,
) -> None:
    answers = []
    for slots in (1, 2, 8):
        directory = tmp_path / f"s{slots}"
        directory.mkdir()
        engine = engine_for(directory, decision={"rule": "odds", "allocation": "balanced"})
        run_to_end(engine, slots=slots)
        answers.append({r.cluster: r.formation for r in engine.store.association()})
        details = [d[3] for c in ("A", "B") for d in engine.store.decided(c)]
        assert details and all(d.startswith("odds evidence") for d in details)
    assert answers == [{"A": "F2", "B": "F1"}] * 3


def test_the_odds_rules_game_pairs_face_the_same_opponent(tmp_path: Path) -> None:
    """Opponents take turns per formation, so the j-th games of two formations meet the
    same team: the odds rule compares them opponent by opponent."""
    rates = {
        "a1": {"F1": 0.30, "F2": 0.40},
        "a2": {"F1": 0.20, "F2": 0.30},
        "b1": {"F1": 0.60, "F2": 0.20},
    }
    decision = {"rule": "odds", "allocation": "balanced"}
    engine = engine_for(tmp_path, rates=rates, decision=decision)
    run_to_end(engine, slots=3)
    rows = engine.store.conn.execute(
        "SELECT formation, opponent FROM jobs WHERE cluster = 'A' ORDER BY seq"
    ).fetchall()
    faced = {f: [o for g, o in rows if g == f] for f in ("F1", "F2")}
    pairs = min(len(faced["F1"]), len(faced["F2"]))
    assert pairs >= 2 and set(faced["F1"]) == {"a1", "a2"}
    assert faced["F1"][:pairs] == faced["F2"][:pairs]


def test_a_retired_formations_games_are_cancelled_queued_and_stopped_leased(
    tmp_path: Path,
) -> None:
    """Decided pairs stop costing games: once F3 retires, its queued games are cancelled,
    its leased ones are named to stop, and a stopped or orphaned one is cancelled, not
    re-issued (`tests/test_stop_games.py` runs the same over the bus)."""
    engine = engine_for(
        tmp_path,
        rates={"a1": {"F1": 0.5, "F2": 0.5, "F3": 0.0}},
        decision={"rule": "odds", "allocation": "balanced"},
        extra={"formations": [{"name": f} for f in ("F1", "F2", "F3")]},
        lease_s=10.0,
    )
    held: list[m.Job] = []
    with engine.store.transaction():
        for now in range(4):  # balanced: the queue grows with the slots asked for
            held += engine.lease_jobs("w", 12, ["synthetic"], float(now))
            engine.replan_all(float(now))
    by = {f: [j for j in held if j.formation == f] for f in ("F1", "F2", "F3")}
    assert min(len(jobs) for jobs in by.values()) >= 3, {f: len(j) for f, j in by.items()}
    assert engine.games_to_stop() == []
    with engine.store.transaction():  # F1 and F3 game pairs, in issue order, until F3 retires
        for first, third in zip(by["F1"][:-1], by["F3"][:-1], strict=False):
            engine.accept_result(play(first), 5.0)
            engine.accept_result(play(third), 5.0)
            engine.replan_all(5.0)
            if engine.unwanted(engine.store.jobs.job(by["F3"][-1].job_id)):
                break
    statuses = {s.formation: s.status for s in engine.plans["A"].formations}
    assert statuses["F3"] == "retired" and statuses["F1"] == "active"
    assert [j for j in engine.store.jobs.rows("queued") if j.formation == "F3"] == []
    leased_f3 = [j for j in engine.store.jobs.rows("leased") if j.formation == "F3"]
    assert leased_f3 and set(engine.games_to_stop()) == {(j.job_id, j.attempt) for j in leased_f3}
    with engine.store.transaction():
        job = next(j for j in held if j.job_id == leased_f3[0].job_id)
        stopped = m.result_of(
            job, ok=False, n=0, k=0, outcomes={}, worker="w", reason="stopped", stopped=True
        )
        assert engine.accept_result(stopped, 6.0).status == "cancelled"
        assert engine.expire_leases(100.0)  # every lease ran out: F3's cancelled, others queued
    states = {j.job_id: j.state for j in engine.store.jobs.rows()}
    assert all(states[j.job_id] == "cancelled" for j in leased_f3)
    assert engine.store.jobs.failed_attempts("A").get("F3", 0) == 0
    assert any(states[j.job_id] == "queued" for j in by["F2"])  # still needed: re-issued
    # what a restart reads back: a job cancelled while leased was not re-issued
    assert engine.store.jobs.reissue_count() == engine.reissued
    with engine.store.transaction():  # a stop nobody sent: a failure like any other
        (again,) = [j for j in engine.lease_jobs("w", 12, ["synthetic"], 101.0) if
                    j.formation == "F2"][:1]  # fmt: skip
        lied = m.result_of(again, ok=False, n=0, k=0, outcomes={}, worker="w", stopped=True)
        assert engine.accept_result(lied, 101.0).status == "retry-scheduled"
    assert engine.store.jobs.failed_attempts("A").get("F2", 0) == 1


@pytest.mark.parametrize(
    ("folds", "now", "expected"),
    [
        ([], 5.0, 0.0),
        ([2.0] * 64, 2.0, 0.0),  # one batch: no rate yet, however large
        ([0.0, 1.5, 3.0], 3.0, 2400.0),  # the first fold starts the clock
        ([0.0, 1.5, 3.0], 9.0, 800.0),  # no fold since: the rate falls
        ([0.0] * 10 + [1.0], 1.0, 3600.0),
    ],
)
def test_the_games_rate_counts_the_folds_after_the_first_batch(
    folds: list[float], now: float, expected: float
) -> None:
    from cornerfarm.coordinator.rates import FoldRate

    rate = FoldRate()
    for t in folds:
        rate.add(t, 20)
    games, set_plays = rate.per_hour(now)
    assert games == pytest.approx(expected)
    assert set_plays == pytest.approx(expected / 60 * 20)  # 20 set plays a game


def test_decided_numbers_stay_and_later_games_are_counted_apart(tmp_path: Path) -> None:
    """The association keeps the games it was decided on; per-team validation games fold
    after it and show as later games; a worker's games done come from the ledger, so a
    restarted coordinator counts them still; the ETA waits for a decided cluster."""
    from cornerfarm.coordinator.table import association_table

    engine = engine_for(tmp_path, extra={"per_team": {"min_games": 6}})
    early = progress.summary(engine, 0.0, 1)
    assert early["eta_s"] is None
    run_to_end(engine)
    rows = {r["cluster"]: r for r in association_table(engine.store)["rows"]}
    stored = {a.cluster: a for a in engine.store.association()}
    for cluster, row in rows.items():
        folded = sum(g for (c, _), (g, _, _) in engine.store.posteriors().items() if c == cluster)
        assert row["games"] == stored[cluster].games  # what decided it, as the log says
        assert row["games"] + row["later_games"] == folded
    assert any(r["later_games"] > 0 for r in rows.values())  # the validation games
    body = progress.summary(engine, 9.0, 1)
    assert body["clusters_decided"] == body["clusters_finished"] == len(rows)
    done = progress.worker_progress(engine, "w", True, 9.0)["done"]
    assert done == sum(g for g, _, _ in engine.store.posteriors().values()) > 0
    again = Engine(engine.campaign, engine.store)  # a restarted coordinator
    assert progress.worker_progress(again, "w", True, 9.0)["done"] == done


def test_a_decided_cluster_is_validating_until_its_per_team_games_are_in(tmp_path: Path) -> None:
    """The table's status and the summary's count say the same: a decided cluster whose
    per-team validation games are still to come is `validating`, not finished."""
    from cornerfarm.coordinator.table import association_table

    engine = engine_for(tmp_path, extra={"per_team": {"min_games": 6}})
    now = 1.0
    while not engine.associations:
        with engine.store.transaction():
            for job in engine.lease_jobs("w", 2, ["synthetic"], now):
                engine.accept_result(play(job), now)
            engine.replan_dirty(now)
        now += 1.0
    cluster = next(iter(engine.associations))
    rows = {r["cluster"]: r for r in association_table(engine.store)["rows"]}
    assert not engine.cluster_finished(cluster)
    assert rows[cluster]["status"] == "validating"
    body = progress.summary(engine, now, 1)
    assert body["clusters_decided"] == len(engine.associations) > body["clusters_finished"]
    run_to_end(engine, now)
    rows = {r["cluster"]: r for r in association_table(engine.store)["rows"]}
    assert all(r["status"] == "finished" for r in rows.values())
