"""The campaign database: exactly-once folds, resume, and refusing another campaign's file."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from cornerfarm.common.errors import StoreError
from cornerfarm.coordinator.campaign import example_path, load_campaign
from cornerfarm.coordinator.store import Store

from .farmkit import write_campaign


@pytest.fixture
def campaign(tmp_path: Path):
    return load_campaign(write_campaign(tmp_path, 7447))


def test_fold_is_exactly_once(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        job = store.add_job("A", "F1", "a1", 7, False, 0.0)
        job = store.lease(job.job_id, "w1", 60.0, 0.0)
        store.fold(job, 37, 5, {"goal": 5}, "w1", {}, 1.0)
    with pytest.raises(sqlite3.IntegrityError), store.transaction():
        store.fold(job, 37, 5, {"goal": 5}, "w1", {}, 2.0)
    assert store.posteriors("A")[("A", "F1")] == (1, 37, 5)
    assert store.ledger_sums() == {("A", "F1"): (1, 37, 5)}


def test_rolled_back_fold_leaves_nothing(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        job = store.lease(store.add_job("A", "F1", "a1", 7, False, 0.0).job_id, "w1", 60.0, 0.0)
    with pytest.raises(RuntimeError), store.transaction():
        store.fold(job, 37, 5, {}, "w1", {}, 1.0)
        raise RuntimeError("crash before commit")
    assert store.ledger_sums() == {}
    assert store.posteriors("A")[("A", "F1")] == (0, 0, 0)
    assert store.job(job.job_id).state == "leased"


def test_resume_keeps_state(tmp_path: Path, campaign) -> None:
    store = Store.create_or_resume(tmp_path / "s.db", campaign)
    with store.transaction():
        store.add_job("A", "F1", "a1", 7, False, 0.0)
    store.close()
    again = Store.create_or_resume(tmp_path / "s.db", campaign)
    assert [j.job_id for j in again.jobs()] == ["j0000000"]
    with again.transaction():
        assert again.add_job("A", "F2", "a1", 7, False, 0.0).job_id == "j0000001"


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
