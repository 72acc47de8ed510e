"""Programs pinned, on real games: two rcss workers on one host, one of which runs its
team through another program (a wrapper script in place of sample_player); the campaign
pins this machine's install (`cornerfarm pins`), so every result of the odd worker is
refused and it exits 7, while the other's games are folded and the campaign ends."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests import rcsskit
from tests.farmkit import cornerfarm, db_value, free_port, logs, start_worker, stop, wait_for

PARAMS, WHY = rcsskit.find_rcss()
pytestmark = [pytest.mark.rcss, pytest.mark.skipif(PARAMS is None, reason=WHY)]


def _odd_helios(tmp_path: Path) -> Path:
    """A copy of the helios-base directory whose sample_player is a wrapper script: the
    same team, played through another program."""
    real = Path(os.environ["CORNERFARM_HELIOS_DIR"])
    odd = tmp_path / "odd-helios"
    odd.mkdir()
    for entry in real.iterdir():
        if entry.name != "sample_player":
            (odd / entry.name).symlink_to(entry)
    wrapper = odd / "sample_player"
    wrapper.write_text(f'#!/bin/sh\nexec {real / "sample_player"} "$@"\n')
    wrapper.chmod(0o755)
    return odd


def test_a_worker_with_other_programs_is_refused_and_the_campaign_ends_right(
    tmp_path: Path,
) -> None:
    port = free_port()
    params = {**PARAMS, "vars": {"helios": "${CORNERFARM_HELIOS_DIR}"}, "time_limit_s": 60}
    path = rcsskit.campaign_file(
        tmp_path,
        params,
        {"listen": [f"tcp/127.0.0.1:{port}"]},
        name="rcss-pins",
        corners=2,
        block_games=1,
        max_games=3,
    )
    shown = subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "pins", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shown.returncode == 0, shown.stderr
    pinned = yaml.safe_load(shown.stdout)["pins"]
    items = {"rcssserver", *(f"{k}/{n}" for k in ("programs", "formation")
                             for n in ("F1", "F1copy", "HighA"))}  # fmt: skip
    assert set(pinned) == items and pinned["rcssserver"].startswith("rcssserver ")
    campaign = yaml.safe_load(path.read_text())
    campaign["pins"] = pinned
    path.write_text(yaml.safe_dump(campaign, sort_keys=False))
    coordinator = cornerfarm("coordinator", str(path), log=tmp_path / "coordinator.log")
    odd = start_worker(
        port, tmp_path, "odd", "--backend", "rcss", "--slots", "1",
        env={"CORNERFARM_HELIOS_DIR": str(_odd_helios(tmp_path))},
    )  # fmt: skip
    db = tmp_path / "farm.db"
    honest = None
    try:  # both play at once, the odd one holding a game first
        wait_for(
            lambda: db_value(db, "SELECT COUNT(*) FROM jobs WHERE worker = 'odd'") == 1,
            60,
            "a game leased to the odd worker",
        )
        honest = start_worker(
            port, tmp_path, "honest", "--backend", "rcss", "--slots", "1", "--exit-when-done"
        )
        assert odd.wait(timeout=240) == 7, logs(tmp_path)
        assert coordinator.wait(timeout=300) == 0, logs(tmp_path)
        assert honest.wait(timeout=60) == 0, logs(tmp_path)
    finally:
        for process in (odd, honest, coordinator):
            if process is not None:
                stop(process)
    log = (tmp_path / "odd.log").read_text()
    assert "WARNING" in log and "programs/" in log and "the campaign pins" in log
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker = 'odd'") == 0
    assert (db_value(db, "SELECT COUNT(*) FROM ledger WHERE worker = 'honest'") or 0) >= 2
    assert (db_value(db, "SELECT SUM(count) FROM rejections WHERE key = 'results'") or 0) >= 1
    assert db_value(db, "SELECT MAX(failures) FROM jobs") == 0  # refused, not failed
    assert rcsskit.processes_in(tmp_path) == []
