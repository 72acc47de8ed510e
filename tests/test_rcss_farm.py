"""A real farm plays real games: coordinator, one worker, backend rcss, a few corner kicks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests import rcsskit
from tests.farmkit import cornerfarm, db_value, free_port, start_worker, stop, wait_for

PARAMS, WHY = rcsskit.find_rcss()
pytestmark = [pytest.mark.rcss, pytest.mark.skipif(PARAMS is None, reason=WHY)]


def logs(tmp: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp.glob("*.log")))


def test_a_campaign_of_real_games_is_played_and_folded(tmp_path: Path) -> None:
    port = free_port()
    path = rcsskit.campaign_file(
        tmp_path,
        {**PARAMS, "time_limit_s": 60},
        {"listen": [f"tcp/127.0.0.1:{port}"]},
        name="rcss-e2e",
        corners=3,
        block_games=1,
        max_games=2,
    )
    coordinator = cornerfarm("coordinator", str(path), log=tmp_path / "coordinator.log")
    worker = start_worker(
        port, tmp_path, "w1", "--backend", "rcss", "--slots", "1", "--exit-when-done"
    )
    try:
        db = tmp_path / "farm.db"
        wait_for(
            lambda: (
                (db_value(db, "SELECT COUNT(*) FROM ledger") or 0) >= 2
                or coordinator.poll() is not None
            ),
            180,
            "two real games folded",
        )
        assert coordinator.wait(timeout=60) == 0, logs(tmp_path)
    finally:
        stop(worker)
        stop(coordinator)
    rows = db_value(
        db, "SELECT json_group_array(json_array(n, k, outcomes, provenance)) FROM ledger"
    )
    games = json.loads(rows)
    assert len(games) >= 2, logs(tmp_path)
    for n, k, outcomes, provenance in games:
        counts = json.loads(outcomes)
        assert n == 3 and sum(counts.values()) == 3
        assert k == counts["goal"] + counts["shot_on_target"]
        assert json.loads(provenance)["rcssserver"].startswith("rcssserver ")
    assert rcsskit.processes_in(tmp_path) == []
