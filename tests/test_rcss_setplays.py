"""Real free kicks and kick-ins on rcssserver with helios-base teams and the shipped
formation files (skipped when absent): staged at the campaign's spots with their play
mode, judged live, and the transcript's replay gives the same verdicts."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from cornerfarm.common.campaign.jobs import job_for
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.situations import KINDS, Situation
from cornerfarm.worker.rcss import settings
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from cornerfarm.worker.rcss.trainer import replay, rules_from_server
from tests import rcsskit

PARAMS, WHY = rcsskit.find_rcss()
pytestmark = [pytest.mark.rcss, pytest.mark.skipif(PARAMS is None, reason=WHY)]
CAMPAIGN = load_campaign(example_path("setplays.yaml"))


def play(tmp_path: Path, key: str, formation: str, opponent: str, set_plays: int = 4):
    job = job_for(CAMPAIGN, "sp-test", 1, key, formation, opponent, 11)
    params = {**job.params, "transcript": True}
    job = msgspec.structs.replace(job, corner_kicks=set_plays, params=params)
    return job, RcssBackend().play(job, tmp_path)


@pytest.mark.parametrize(
    ("key", "formation", "opponent", "mode", "first_spot"),
    [
        ("free_kick:zonal", "Crowd", "Zonal", "free_kick_l", "(move (ball) 27.50 0.00)"),
        ("kick_in:man-marking", "Near", "Man", "kick_in_l", "(move (ball) 36.00 -34.00)"),
    ],
)
def test_a_set_play_is_staged_at_its_spots_and_judged(
    tmp_path: Path, key: str, formation: str, opponent: str, mode: str, first_spot: str
) -> None:
    job, outcome = play(tmp_path, key, formation, opponent)
    assert outcome.n == 4 and sum(outcome.outcomes.values()) == 4
    assert set(outcome.outcomes) == set(OUTCOMES)
    assert outcome.k == sum(outcome.outcomes[name] for name in job.success)
    prov = outcome.provenance
    assert prov["situation"] == job.situation and prov["side"] == "l"
    assert prov["unseen_cycles"] == 0 and prov["server_errors"] == 0, prov
    # the shipped formation files, laid over helios-base's own directory
    laid = (tmp_path / "formations_l" / KINDS[job.situation].our_role).read_text()
    assert laid.startswith('{"version": "cornerfarm-1"')
    transcript = (tmp_path / "trainer.log").read_text().splitlines()
    sent = [line[2:] for line in transcript if line.startswith("> ")]
    assert f"(change_mode {mode})" in sent and first_spot in sent
    assert "(change_mode corner_kick_l)" not in sent
    if job.situation == Situation.KICK_IN:  # both touchlines, in turn
        assert "(move (ball) 30.00 34.00)" in sent
    # the recorded cycles, judged again, give the live verdicts
    rules = settings.resolve_params(job.params).judge("Attack", "l", job.situation, job.success)
    judged = replay(transcript, rules)
    live = [verdict for verdict, _kick, _end in prov["corners"]]
    assert [v.outcome for v in judged if v.outcome != "restage"] == live
    assert rules_from_server(rules, {}).staged_mode == job.situation
