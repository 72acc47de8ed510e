"""The campaign database: exactly-once folds, resume, and refusing another campaign's file."""

from __future__ import annotations

import json
import random
import re
import sqlite3
from pathlib import Path

import pytest

from cornerfarm.common.campaign.fingerprint import legacy_digest
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.errors import StoreError
from cornerfarm.coordinator.schema import SCHEMA_VERSION
from cornerfarm.coordinator.store import JobCounts, Store

from .farmkit import write_campaign

TOKEN = "5" * 32
"""A lease's token, as the engine would make one."""


@pytest.fixture
def campaign(tmp_path: Path):
    return load_campaign(write_campaign(tmp_path, 7447))


def test_fold_is_exactly_once(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        job = store.jobs.add_job("A", "F1", "a1", 7, False, 0.0)
        job = store.jobs.lease(job.job_id, "w1", 60.0, 0.0, TOKEN)
        store.fold(job, 37, 5, {"goal": 5}, "w1", {}, 1.0)
    with pytest.raises(sqlite3.IntegrityError), store.transaction():
        store.fold(job, 37, 5, {"goal": 5}, "w1", {}, 2.0)
    assert store.posteriors("A")[("A", "F1")] == (1, 37, 5)
    assert store.ledger_sums() == {("A", "F1"): (1, 37, 5)}


def test_rolled_back_fold_leaves_nothing(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        job = store.jobs.lease(
            store.jobs.add_job("A", "F1", "a1", 7, False, 0.0).job_id, "w1", 60.0, 0.0, TOKEN
        )
    with pytest.raises(RuntimeError), store.transaction():
        store.fold(job, 37, 5, {}, "w1", {}, 1.0)
        raise RuntimeError("crash before commit")
    assert store.ledger_sums() == {}
    assert store.posteriors("A")[("A", "F1")] == (0, 0, 0)
    assert store.jobs.job(job.job_id).state == "leased"


def test_resume_keeps_state(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        store.jobs.add_job("A", "F1", "a1", 7, False, 0.0)
    store.close()
    again = Store.create_or_resume(tmp_path / "s.db", campaign)
    assert [j.job_id for j in again.jobs.rows()] == ["j0000000"]
    with again.transaction():
        assert again.jobs.add_job("A", "F2", "a1", 7, False, 0.0).job_id == "j0000001"


def test_another_campaigns_database_is_refused(tmp_path: Path, campaign) -> None:
    Store.create_or_resume(tmp_path / "s.db", campaign).close()
    other = load_campaign(example_path("paper.yaml"))
    with pytest.raises(StoreError, match="holds campaign 'farmtest'"):
        Store.create_or_resume(tmp_path / "s.db", other)


def test_read_only_of_missing_or_foreign_file(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no such campaign database"):
        Store.read_only(tmp_path / "none.db")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a campaign database"):
        Store.read_only(junk)


def _sql_counts(store: Store) -> JobCounts:
    """The counts straight from the table, the way the counters must see them."""
    fresh = JobCounts()
    for cluster, formation, opponent, state, seq, failures in store.conn.execute(
        "SELECT cluster, formation, opponent, state, seq, failures FROM jobs"
    ):
        fresh.failed_attempts[(cluster, formation)] += failures
        fresh.by_state[state] += 1
        fresh.created[(cluster, formation, opponent)] += 1
        fresh.created_by_formation[(cluster, formation)] += 1
        if state in ("queued", "leased"):
            fresh.live[(cluster, formation)] += 1
            fresh.live_by_team[(cluster, formation, opponent)] += 1
        fresh.next_seq = max(fresh.next_seq, seq + 1)
    flagged = store.conn.execute("SELECT cluster, formation, opponent, reason FROM flagged")
    for cluster, formation, opponent, reason in flagged:
        fresh.flagged.setdefault(cluster, {})[(formation, opponent)] = reason
    return fresh


def _nonzero(c: JobCounts) -> tuple[object, ...]:
    return (
        +c.by_state,
        +c.live,
        +c.live_by_team,
        +c.created,
        +c.created_by_formation,
        +c.failed_attempts,
        c.flagged,
        c.next_seq,
    )


def test_in_memory_job_counts_follow_every_write(tmp_path: Path, campaign) -> None:
    """Random adds, leases, folds, requeues, give-ups, drops and a rollback: the
    counters the hot path reads always equal COUNT(*) over the table."""
    rng = random.Random(11)
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    pairings = [("A", f, o) for f in ("F1", "F2") for o in ("a1", "a2")]
    pairings += [("B", f, "b1") for f in ("F1", "F2")]
    for step in range(400):
        with store.transaction():
            for _ in range(rng.randint(1, 4)):
                op = rng.random()
                queued = store.jobs.rows("queued")
                leased = store.jobs.rows("leased")
                if op < 0.35 or not (queued or leased):
                    store.jobs.add_job(*rng.choice(pairings), 7, False, float(step))
                elif op < 0.6 and queued:
                    store.jobs.lease(rng.choice(queued), "w1", step + 60.0, float(step), TOKEN)
                elif op < 0.8 and leased:
                    store.fold(rng.choice(leased), 37, 4, {}, "w1", {}, float(step))
                elif op < 0.85 and leased:
                    store.jobs.requeue(rng.choice(leased).job_id, float(step), "lost")
                elif op < 0.9 and leased:
                    store.jobs.retry(rng.choice(leased), "game failed", float(step))
                elif op < 0.95 and leased:
                    store.jobs.give_up(rng.choice(leased), "broken", float(step))
                else:
                    store.jobs.cancel_queued("B", float(step))
        assert _nonzero(store.jobs.counts) == _nonzero(_sql_counts(store)), step
    with pytest.raises(RuntimeError), store.transaction():
        store.jobs.add_job("A", "F1", "a1", 7, False, 999.0)
        raise RuntimeError("crash before commit")
    assert _nonzero(store.jobs.counts) == _nonzero(_sql_counts(store))
    store.close()
    again = Store.create_or_resume(tmp_path / "s.db", campaign)
    assert _nonzero(again.jobs.counts) == _nonzero(_sql_counts(again))
    in_flight = dict(
        again.conn.execute(
            "SELECT formation, COUNT(*) FROM jobs WHERE cluster = 'A'"
            " AND state IN ('queued', 'leased') GROUP BY formation"
        ).fetchall()
    )
    assert again.jobs.in_flight("A") == in_flight


def _as_schema_1(path: Path, campaign) -> None:
    """Rewrite a database as schema 1 wrote it: a cancelled job was 'failed', and the
    fingerprint was the narrower one."""
    conn = sqlite3.connect(path)
    with conn:
        conn.execute(
            "UPDATE jobs SET state = 'failed' WHERE state = 'cancelled'"
            " AND last_error = 'cluster finished'"
        )
        conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
        conn.execute("DELETE FROM meta WHERE key = 'fingerprint_body'")
        conn.execute(
            "UPDATE meta SET value = ? WHERE key = 'fingerprint'", (legacy_digest(campaign),)
        )
    conn.close()


def test_a_schema_1_database_is_upgraded_on_resume(tmp_path: Path, campaign, caplog) -> None:
    path = tmp_path / "s.db"
    store = Store.create_or_resume(path, campaign)
    with store.transaction():
        broken = store.jobs.lease(
            store.jobs.add_job("A", "F1", "a1", 7, False, 0.0), "w1", 60.0, 0.0, TOKEN
        )
        store.jobs.give_up(broken, "player crashed", 1.0)
        store.jobs.add_job("A", "F2", "a1", 7, False, 1.0)
        store.jobs.add_job("A", "F2", "a2", 7, False, 1.0)
        assert store.jobs.cancel_queued("A", 2.0) == 2
    store.close()
    _as_schema_1(path, campaign)
    with caplog.at_level("WARNING"):
        store = Store.create_or_resume(path, campaign)
    assert "schema 1 -> 2: 2 jobs" in caplog.text
    assert store.meta("schema") == str(SCHEMA_VERSION)
    assert store.meta("fingerprint") == campaign.fingerprint
    assert store.jobs.counts_by_state() == {"cancelled": 2, "failed": 1}
    given_up = store.conn.execute(
        "SELECT formation, opponent, COUNT(*) FROM jobs WHERE cluster = 'A' AND state = 'failed'"
        " GROUP BY formation, opponent"
    ).fetchall()
    assert given_up == [("F1", "a1", 1)]  # the cancelled ones are not
    store.close()


def test_a_schema_2_database_is_upgraded_to_turns_and_counted_rejections(
    tmp_path: Path, campaign, caplog
) -> None:
    path = tmp_path / "s.db"
    store = Store.create_or_resume(path, campaign)
    with store.transaction():
        for cluster in ("A", "A", "B", "A"):
            store.jobs.add_job(cluster, "F1", "a1", 7, False, 0.0)
    store.close()
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("DROP INDEX jobs_turn")
        conn.execute("ALTER TABLE jobs DROP COLUMN turn")
        conn.execute("ALTER TABLE rejections DROP COLUMN count")
        conn.execute("INSERT INTO rejections VALUES (1.0, 'jobs', 'junk')")
        conn.execute("UPDATE meta SET value = '2' WHERE key = 'schema'")
    conn.close()
    with caplog.at_level("WARNING"):
        store = Store.create_or_resume(path, campaign)
    assert "schema 2 -> 3" in caplog.text and store.meta("schema") == str(SCHEMA_VERSION)
    turns = store.conn.execute("SELECT cluster, turn FROM jobs ORDER BY seq").fetchall()
    assert turns == [("A", 0), ("A", 1), ("B", 0), ("A", 2)]
    assert [row.cluster for row in store.jobs.queued(4)] == ["A", "B", "A", "A"]
    with store.transaction():
        store.add_rejections([(2.0, "jobs", "41 more refused within the minute", 41)])
    assert store.rejection_count() == 42
    store.close()


def test_a_schema_3_database_gains_the_opponents_positions(
    tmp_path: Path, campaign, caplog
) -> None:
    path = tmp_path / "s.db"
    Store.create_or_resume(path, campaign).close()
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("ALTER TABLE opponents DROP COLUMN positions")
        conn.execute("UPDATE meta SET value = '3' WHERE key = 'schema'")
    conn.close()
    with caplog.at_level("WARNING"):
        store = Store.create_or_resume(path, campaign)
    assert "schema 3 -> 4" in caplog.text and store.meta("schema") == str(SCHEMA_VERSION)
    columns = {row[1] for row in store.conn.execute("PRAGMA table_info(opponents)")}
    assert "positions" in columns
    store.close()


def test_a_database_of_a_newer_schema_is_refused(tmp_path: Path, campaign) -> None:
    path = tmp_path / "s.db"
    Store.create_or_resume(path, campaign).close()
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema'")
    conn.close()
    with pytest.raises(StoreError, match=rf"schema '99'.*schemas 1 to {SCHEMA_VERSION}"):
        Store.create_or_resume(path, campaign)


def test_a_resume_with_changed_settings_is_refused_naming_each_change(tmp_path: Path) -> None:
    source = write_campaign(tmp_path, 7447, decision={"rope": [-0.015, 0.015]})
    path = tmp_path / "s.db"
    Store.create_or_resume(path, load_campaign(source)).close()
    changed = write_campaign(
        tmp_path, 7447, decision={"rope": [-0.02, 0.02]}, backend_params={"fail_rate": 0.1}
    )
    with pytest.raises(StoreError) as refused:
        Store.create_or_resume(path, load_campaign(changed))
    message = str(refused.value)
    assert "decision.rope: [-0.015, 0.015] -> [-0.02, 0.02]" in message
    assert 'backend.params: {"duration_s": 0.0} -> {"duration_s": 0.0, "fail_rate": 0.1}' in message
    assert message.count(" -> ") == 2
    # The bus is not part of what a campaign finds: another port resumes.
    moved = load_campaign(write_campaign(tmp_path, 7448, decision={"rope": [-0.015, 0.015]}))
    Store.create_or_resume(path, moved).close()


def test_a_schema_1_database_of_another_campaign_is_still_refused(tmp_path: Path, campaign) -> None:
    path = tmp_path / "s.db"
    Store.create_or_resume(path, campaign).close()
    _as_schema_1(path, campaign)
    other = load_campaign(write_campaign(tmp_path, 7447, decision={"block_games": 3}))
    assert legacy_digest(other) == legacy_digest(campaign)  # the old fingerprint cannot tell
    Store.create_or_resume(path, other).close()  # ... so schema 1 resumes it, as it did
    third = load_campaign(write_campaign(tmp_path, 7447, rates={"a1": {"F1": 0.2, "F2": 0.3}}))
    with pytest.raises(StoreError, match="holds campaign 'farmtest' with other settings"):
        Store.create_or_resume(path, third)


def test_settings_added_later_keep_older_databases_resumable(tmp_path: Path) -> None:
    """decision.threshold and decision.tie_break came after schema 2: at the values that
    do what those databases did (heuristic, variance) they are left out of the
    fingerprint, so such a database resumes; at another value the resume is refused,
    naming the setting. Under the paper rule the threshold decides nothing."""
    path = tmp_path / "s.db"
    old_glr = {"rule": "glr", "threshold": "heuristic"}
    Store.create_or_resume(
        path, load_campaign(write_campaign(tmp_path, 7447, decision=old_glr))
    ).close()
    body = json.loads(
        sqlite3.connect(path)
        .execute("SELECT value FROM meta WHERE key = 'fingerprint_body'")
        .fetchone()[0]
    )
    assert "decision.threshold" not in body and "decision.tie_break" not in body
    proven = load_campaign(write_campaign(tmp_path, 7447, decision={"rule": "glr"}))
    with pytest.raises(StoreError, match=re.escape('decision.threshold: (absent) -> "proven"')):
        Store.create_or_resume(path, proven)
    Store.create_or_resume(
        path, load_campaign(write_campaign(tmp_path, 7447, decision=old_glr))
    ).close()
    paper = tmp_path / "p.db"
    Store.create_or_resume(paper, load_campaign(write_campaign(tmp_path, 7447))).close()
    again = load_campaign(write_campaign(tmp_path, 7447, decision={"threshold": "heuristic"}))
    Store.create_or_resume(paper, again).close()


def test_reissued_games_are_counted_again_after_a_restart(tmp_path: Path, campaign) -> None:
    path = tmp_path / "s.db"
    store = Store.create_or_resume(path, campaign)
    with store.transaction():
        first = store.jobs.lease(
            store.jobs.add_job("A", "F1", "a1", 7, False, 0.0), "w1", 60.0, 0.0, TOKEN
        )
        store.jobs.retry(first, "player crashed", 1.0)  # re-queued: one re-issue
        again = store.jobs.lease(store.jobs.job(first.job_id), "w2", 60.0, 2.0, TOKEN)  # type: ignore[arg-type]
        store.jobs.retry(again, "player crashed", 3.0)  # and a second one
        store.jobs.add_job("A", "F2", "a1", 7, False, 0.0)  # never issued
    assert store.jobs.reissue_count() == 2
    store.close()
    assert Store.create_or_resume(path, campaign).jobs.reissue_count() == 2


def test_a_database_no_coordinator_upgraded_reads_as_the_current_schema(
    tmp_path: Path, campaign
) -> None:
    """`table --db` and the Selector read a schema-4 database (no lease tokens, no
    excluded results, no pins) without changing it."""
    from cornerfarm.coordinator.table import association_table

    path = tmp_path / "s.db"
    store = Store.create_or_resume(path, campaign)
    with store.transaction():
        job = store.jobs.lease(
            store.jobs.add_job("A", "F1", "a1", 7, False, 0.0), "w1", 60.0, 0.0, TOKEN
        )
        store.fold(job, 37, 5, {"goal": 5, "captured": 32}, "w1", {}, 1.0)
    store.close()
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("ALTER TABLE ledger DROP COLUMN excluded")
        conn.execute("ALTER TABLE jobs DROP COLUMN token")
        conn.execute("DROP TABLE pins")
        conn.execute("DROP TABLE excluded_workers")
        conn.execute("UPDATE meta SET value = '4' WHERE key = 'schema'")
    conn.close()
    old = Store.read_only(path)
    try:
        assert [e.worker for e in old.ledger()] == ["w1"] and not old.ledger()[0].excluded
        assert old.jobs.job(job.job_id).token is None  # type: ignore[union-attr]
        table = association_table(old)
        assert table["pins"] == {} and table["excluded_workers"] == {}
        assert old.meta("schema") == "4"  # read, not upgraded
    finally:
        old.close()
