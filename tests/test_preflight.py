"""A worker refuses to start when it could not run the campaign's games, saying why."""

from __future__ import annotations

import pytest

from cornerfarm.common.campaign.jobs import probe_jobs
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.errors import BackendError
from cornerfarm.worker.preflight import preflight


def test_synthetic_needs_nothing() -> None:
    preflight(["synthetic"], load_campaign(example_path("paper.yaml")))


def test_probe_jobs_cover_every_formation_and_opponent() -> None:
    campaign = load_campaign(example_path("paper.yaml"))
    jobs = probe_jobs(campaign)
    assert {j.formation for j in jobs} == {"F1", "F2", "F3"}
    assert {j.opponent for j in jobs} == {o.name for o in campaign.opponents}


def test_rcss_without_its_programs_names_each_one(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("CORNERFARM_RCSSSERVER", "CORNERFARM_HELIOS_DIR"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(BackendError) as info:
        preflight(["rcss"], load_campaign(example_path("helios.yaml")))
    text = str(info.value)
    assert "rcssserver" in text and "CORNERFARM_RCSSSERVER" in text
    # each unset variable is named once, with what to do and where it is used
    unset = "environment variable CORNERFARM_HELIOS_DIR is not set (export it): used by"
    assert text.count(unset) == 1, text
    assert "backend.params.player, backend.params.coach, formation Near.player, and" in text
