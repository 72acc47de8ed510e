"""Real corner-kick-only games on rcssserver with helios-base teams (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cornerfarm.common.errors import BackendError, GameFailedError
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from tests import rcsskit

PARAMS, WHY = rcsskit.find_rcss()
pytestmark = [pytest.mark.rcss, pytest.mark.skipif(PARAMS is None, reason=WHY)]


def test_a_real_game_stages_and_judges_every_corner(tmp_path: Path) -> None:
    job = rcsskit.job({**PARAMS, "transcript": True, "game_log": True}, corners=3)
    outcome = RcssBackend().play(job, tmp_path)
    assert outcome.n == 3
    assert set(outcome.outcomes) == set(OUTCOMES)
    assert sum(outcome.outcomes.values()) == 3
    assert outcome.k == outcome.outcomes["goal"] + outcome.outcomes["shot_on_target"]
    prov = outcome.provenance
    assert prov["rcssserver"].startswith("rcssserver ")
    assert prov["side"] == "l" and prov["seed"] == 3
    assert len(prov["corners"]) == 3
    # players start at home: the kick comes within 15-35 cycles of staging
    assert all(10 <= kick <= 40 for _, kick, _ in prov["corners"]), prov["corners"]
    pins = prov["pins"]  # what the game was played with, by content
    assert set(pins) == {
        "rcssserver", "programs/F1", "programs/HighA", "formation/F1", "formation/HighA"
    }  # fmt: skip
    assert pins["rcssserver"] == prov["rcssserver"]
    assert pins == RcssBackend().pins(job)  # what `cornerfarm pins` computes, the same
    assert prov["wall_s"] > 0 and prov["cpu_s"] > 0
    # every cycle was judged on its own see_global, and the server refused nothing
    assert prov["unseen_cycles"] == 0 and prov["server_errors"] == 0, prov
    # who spent the CPU: 22 players cost more than the server; the split, read before
    # the game ends, is at most what the reaped processes used in all
    split = prov["cpu_split_s"]
    assert set(split) == {"players", "rcssserver", "coaches", "trainer"}
    assert split["players"] > split["rcssserver"] > 0 and split["trainer"] > 0
    assert split["trainer"] == prov["trainer_cpu_s"]
    assert 0.5 * prov["cpu_s"] < split["players"] + split["rcssserver"] + split["coaches"]
    assert split["players"] + split["rcssserver"] + split["coaches"] <= prov["cpu_s"] + 0.05
    assert (tmp_path / "game.rcg.gz").stat().st_size > 1000
    transcript = (tmp_path / "trainer.log").read_text()
    assert transcript.count("> (change_mode corner_kick_l)") == 3 + prov["restaged"]
    assert rcsskit.processes_in(tmp_path) == []


def test_a_formation_file_gets_a_team_directory_of_its_own(tmp_path: Path) -> None:
    ours, _ = rcsskit.formation_dirs()
    spec = {
        "name": "F1file",
        "team": "Attack",
        "formation_file": str(ours / "kickin-our-formation.conf"),
        "base_formation_dir": str(ours),
    }
    job = rcsskit.job(PARAMS, corners=1, formation_spec=spec)
    outcome = RcssBackend().play(job, tmp_path)
    assert outcome.n == 1
    laid = tmp_path / "formations_l"
    assert (laid / "kickin-our-formation.conf").read_bytes() == (
        ours / "kickin-our-formation.conf"
    ).read_bytes()
    assert len(list(laid.iterdir())) == 14


def test_a_team_that_never_connects_fails_the_game_and_leaves_nothing(tmp_path: Path) -> None:
    job = rcsskit.job(
        {**PARAMS, "connect_timeout_s": 5},
        corners=2,
        opponent_spec={
            "name": "Broken",
            "formation_dir": str(rcsskit.formation_dirs()[1]),
            "player": "sh -c 'exit 3'",
            "coach": "",
        },
    )
    with pytest.raises(GameFailedError, match="Broken player 1 exited with code 3"):
        RcssBackend().play(job, tmp_path)
    assert rcsskit.processes_in(tmp_path) == []


def test_the_time_limit_stops_a_game_and_cleans_up(tmp_path: Path) -> None:
    job = rcsskit.job({**PARAMS, "time_limit_s": 4}, corners=200)
    with pytest.raises(GameFailedError, match="time limit of 4 s"):
        RcssBackend().play(job, tmp_path)
    assert rcsskit.processes_in(tmp_path) == []


def test_a_job_this_machine_cannot_run_is_refused_before_anything_starts(tmp_path: Path) -> None:
    job = rcsskit.job(
        PARAMS,
        corners=1,
        success=["goal", "penalty"],
        opponent_spec={"name": "Gone", "formation_dir": str(tmp_path / "none")},
    )
    with pytest.raises(BackendError, match="cannot run here") as caught:
        RcssBackend().play(job, tmp_path)
    assert "penalty" in str(caught.value) and "is not a directory" in str(caught.value)
    assert not (tmp_path / "rcssserver.log").exists()


def test_a_workdir_with_spaces_plays(tmp_path: Path) -> None:
    """rcssserver's own option parser splits at spaces: no path of ours reaches it."""
    job = rcsskit.job({**PARAMS, "game_log": True}, corners=1)
    outcome = RcssBackend().play(job, tmp_path / "a dir with spaces")
    assert outcome.n == 1
    assert (tmp_path / "a dir with spaces" / "game.rcg.gz").stat().st_size > 1000
