"""Real games and a worker that dies: its game stops with it, and the job is played again
(skipped, with the reason, where rcssserver or helios-base is absent)."""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from cornerfarm.common.errors import GameFailedError
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.ports import lease_ports
from cornerfarm.worker.slot import children_of as children
from tests import rcsskit
from tests.farmkit import cornerfarm, db_value, free_port, start_worker, stop, wait_for

PARAMS, WHY = rcsskit.find_rcss()
pytestmark = [pytest.mark.rcss, pytest.mark.skipif(PARAMS is None, reason=WHY)]


def campaign_file(tmp: Path, port: int) -> Path:
    return rcsskit.campaign_file(
        tmp,
        {**PARAMS, "time_limit_s": 120},
        {"listen": [f"tcp/127.0.0.1:{port}"], "job_lease_s": 60},
        name="rcss-faults",
        corners=12,
        block_games=1,
        max_games=2,
    )


def test_a_sigkilled_workers_real_game_stops_within_two_seconds(tmp_path: Path) -> None:
    port = free_port()
    coordinator = cornerfarm(
        "coordinator", str(campaign_file(tmp_path, port)), log=tmp_path / "coordinator.log"
    )
    victim = start_worker(port, tmp_path, "victim", "--backend", "rcss", "--slots", "1")
    games = tmp_path / "games-victim"
    rescuer = None
    try:
        wait_for(
            lambda: any("rcssserver" in _cmd(pid) for pid in rcsskit.processes_in(games)),
            60,
            "a real game on the victim",
        )
        db = tmp_path / "farm.db"
        job = db_value(db, "SELECT job_id FROM jobs WHERE state = 'leased' AND worker = 'victim'")
        slots = children(victim.pid)
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
        time.sleep(2.0)
        assert rcsskit.processes_in(games) == [], [_cmd(p) for p in rcsskit.processes_in(games)]
        left = {pid: (_state(pid), _cmd(pid)) for pid in slots if _state(pid) not in ("", "Z")}
        assert left == {}, f"slots still running 2 s after their worker's SIGKILL: {left}"
        rescuer = start_worker(
            port, tmp_path, "rescuer", "--backend", "rcss", "--slots", "1", "--exit-when-done"
        )
        assert coordinator.wait(timeout=240) == 0
        assert db_value(db, "SELECT attempt FROM ledger WHERE job_id = ?", (job,)) == 2
        assert db_value(db, "SELECT worker FROM ledger WHERE job_id = ?", (job,)) == "rescuer"
        assert db_value(db, "SELECT COUNT(*) FROM ledger") == 2
    finally:
        if rescuer is not None:
            stop(rescuer)
        stop(coordinator)
    assert rcsskit.processes_in(tmp_path) == []


def _state(pid: int) -> str:
    """A process's state letter ('' once it is gone; 'Z' for a zombie, which runs nothing)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def _cmd(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _game_processes(workdir: Path) -> dict[str, int]:
    """label -> pid of a running game's server and players ('rcssserver', 'player')."""
    found: dict[str, int] = {}
    for pid in rcsskit.processes_in(workdir):
        cmd = _cmd(pid)
        if "rcssserver" in cmd:
            found.setdefault("rcssserver", pid)
        elif "sample_player" in cmd:
            found.setdefault("player", pid)
    return found


@pytest.mark.parametrize(
    ("victim", "sig", "reason"),
    [
        ("rcssserver", signal.SIGSEGV, "rcssserver"),  # it may hang in its own handler
        ("player", signal.SIGKILL, "player 1 was killed by SIGKILL"),
        ("player", signal.SIGSTOP, "player 1 is stopped (not exited)"),
    ],
)
def test_a_real_program_failing_mid_game_fails_the_game_and_leaves_nothing(
    tmp_path: Path, victim: str, sig: signal.Signals, reason: str
) -> None:
    """A crashed server, a crashed player, a player stopped without exiting: each is a
    failed game with its reason, within a bounded time; the ports are free again."""
    with lease_ports(32000) as lease:
        base = lease.triple.port
    job = rcsskit.job({**PARAMS, "port_base": base, "think_timeout_s": 5}, corners=60)  # type: ignore[dict-item]
    workdir = tmp_path / "game"
    failure: list[BaseException] = []

    def play() -> None:
        try:
            RcssBackend().play(job, workdir)
        except BaseException as exc:  # the outcome under test
            failure.append(exc)

    game = threading.Thread(target=play, daemon=True)
    game.start()
    wait_for(lambda: {"rcssserver", "player"} <= set(_game_processes(workdir)), 60, "the game")
    time.sleep(2.0)  # corners under way
    os.kill(_game_processes(workdir)[victim], sig)
    hit = time.monotonic()
    game.join(timeout=30)
    assert not game.is_alive(), "the game did not end"
    elapsed = time.monotonic() - hit
    assert failure and isinstance(failure[0], GameFailedError), failure
    assert reason in str(failure[0])
    assert elapsed < 20, elapsed
    assert rcsskit.processes_in(workdir) == []
    with lease_ports(base, tries=1) as again:  # the same triple binds and locks again
        assert again.triple.port == base
    print(f"{victim} {sig.name}: failed after {elapsed:.1f} s: {str(failure[0])[:100]}")


def test_slots_auto_measures_a_probe_game_of_the_campaign(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from cornerfarm.cli.worker_cmd import resolve_slots
    from cornerfarm.common.campaign.loader import load_campaign

    campaign = load_campaign(campaign_file(tmp_path, free_port()))
    with caplog.at_level("INFO"):
        slots = resolve_slots("auto", ["rcss"], campaign)
    assert 1 <= slots <= 4 * os.cpu_count()  # type: ignore[operator]
    assert "a probe game kept" in caplog.text
    print(caplog.text.strip().splitlines()[-1])


def test_slots_auto_tries_its_probe_game_again_then_names_the_slots_to_give(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A probe game whose players exit at once (a real rcssserver, `false` as the
    player): tried PROBE_ATTEMPTS times, then the worker is told which --slots N to give."""
    from cornerfarm.cli.worker_cmd import resolve_slots
    from cornerfarm.common.campaign.loader import load_campaign
    from cornerfarm.common.errors import BackendError
    from cornerfarm.worker.rcss.slots import PROBE_ATTEMPTS, auto_slots

    false = shutil.which("false")
    assert false is not None
    path = rcsskit.campaign_file(
        tmp_path, {**PARAMS, "player": false, "coach": "", "time_limit_s": 30},
        {"listen": [f"tcp/127.0.0.1:{free_port()}"]}, name="rcss-probe", corners=2,
        block_games=1, max_games=2,
    )  # fmt: skip
    with caplog.at_level("WARNING"), pytest.raises(BackendError) as info:
        resolve_slots("auto", ["rcss"], load_campaign(path))
    tries = [r for r in caplog.records if "probe game" in r.getMessage()]
    assert len(tries) == PROBE_ATTEMPTS, caplog.text
    assert f"give --slots N instead (N = {auto_slots()} is cores / 1.2 here)" in str(info.value)
