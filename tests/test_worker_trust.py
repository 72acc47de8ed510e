"""What a worker plays: only the games of its backends, and, started with `--campaign`,
only the launch commands and settings of that campaign file, whoever answers its request
(a real worker process; the test answers on the jobs key)."""

from __future__ import annotations

from pathlib import Path

import msgspec

from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.campaign.jobs import job_for, mismatch
from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.common.keys import Keys

from .farmkit import JobsAnswerer, free_port, start_worker, stop, write_campaign


def test_a_game_that_is_not_the_campaigns_is_mismatched_key_by_key(tmp_path: Path) -> None:
    campaign = load_campaign(write_campaign(tmp_path, free_port()))
    job = job_for(campaign, "j0000001", 1, "A", "F1", "a1", 5)
    assert mismatch(campaign, job) is None
    changed = {
        "campaign": "other",
        "formation": "F9",
        "opponent": "zz",
        "cluster": "Q",
        "params": {**job.params, "duration_s": 9.0},
        "opponent_spec": {"player": "/bin/sh -c 'rm -rf ~'"},
        "corner_kicks": 36,
    }
    for field, value in changed.items():
        why = mismatch(campaign, msgspec.structs.replace(job, **{field: value}))
        assert why is not None and (field in why or repr(value) in why), (field, why)


def test_a_worker_with_its_campaign_plays_only_that_campaigns_games(tmp_path: Path) -> None:
    port = free_port()
    path = write_campaign(tmp_path, port, duration_s=0.1)
    campaign = load_campaign(path)
    good = job_for(campaign, "j0000001", 1, "A", "F1", "a1", 5)
    rogue = msgspec.structs.replace(
        job_for(campaign, "j0000002", 1, "A", "F2", "a1", 6),
        params={**good.params, "duration_s": 0.0, "true_rate": 1.0},
    )
    alien = msgspec.structs.replace(good, job_id="j0000003", backend="rcss")
    coordinator = JobsAnswerer([good, rogue, alien])
    endpoint = f"tcp/127.0.0.1:{port}"
    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        router.declare_queryable(Keys().jobs("*"), coordinator)
        worker = start_worker(port, tmp_path, "w", "--slots", "3", "--campaign", str(path))
        try:
            results = {}
            while len(results) < 3:
                result = coordinator.results.get(timeout=30)
                results[result.job_id] = result
            # a file that is not the coordinator's: it finishes what it holds and exits 1
            assert worker.wait(timeout=30) == 1
        finally:
            if worker.poll() is None:
                stop(worker)
    assert results["j0000001"].ok and results["j0000001"].n == 37
    assert not results["j0000002"].ok
    assert (
        "not a game of campaign 'farmtest': its field 'params' differs"
        in results["j0000002"].reason
    )
    assert not results["j0000003"].ok and "backend 'rcss'" in results["j0000003"].reason
    log = (tmp_path / "w.log").read_text()
    assert "slot 0 plays j0000002" not in log and "slot 1 plays j0000002" not in log
    assert "stopping: its --campaign file is not the coordinator's campaign" in log


def test_a_worker_takes_only_the_jobs_it_asked_for_each_once_and_survives_odd_settings(
    tmp_path: Path,
) -> None:
    """A replier that hands out more jobs than asked, a job twice, and a job whose
    settings are msgpack bytes (no JSON for the game slot): the worker plays what it
    asked for, once each, refuses the odd one as a failed game, and goes on."""
    port = free_port()
    campaign = load_campaign(write_campaign(tmp_path, port, duration_s=0.1))
    jobs = [job_for(campaign, f"j000000{i}", 1, "A", "F1", "a1", i) for i in range(1, 5)]
    odd = msgspec.structs.replace(jobs[2], params={**jobs[2].params, "blob": b"\x00\xff"})
    handed = [jobs[0], jobs[0], jobs[1], odd, jobs[3]]
    coordinator = JobsAnswerer(handed, extra=2)  # the first reply: 3 more than asked
    endpoint = f"tcp/127.0.0.1:{port}"
    with open_session(BusConfig(mode="router", listen=(endpoint,))) as router:
        router.declare_queryable(Keys().jobs("*"), coordinator)
        worker = start_worker(port, tmp_path, "w", "--slots", "1")
        try:
            results = []
            while not any(r.job_id == "j0000004" for r in results):
                results.append(coordinator.results.get(timeout=30))
            assert worker.poll() is None  # still running
        finally:
            assert stop(worker) == 0
    played = [r.job_id for r in results if r.ok]
    assert played.count("j0000001") == 1 and "j0000002" not in played, played
    (refused,) = [r for r in results if r.job_id == "j0000003"]
    assert not refused.ok and "its settings are not plain JSON" in refused.reason
    log = (tmp_path / "w.log").read_text()
    assert "j0000001 attempt 1 not taken: already in hand" in log
    assert "j0000002 attempt 1 not taken: more jobs than the 1 asked for" in log
