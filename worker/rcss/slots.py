"""How many real games one machine should run at once (`--slots auto`).

With the campaign (`cornerfarm worker --slots auto --campaign FILE`) the worker measures:
it plays one short probe game of the campaign's first pairing and divides the cores by
the cores that game kept busy (`measured_slots`). Without it, the ratio below is used.

A whole 6000-cycle synch-mode game of two helios-base teams keeps about 1.6 cores busy;
a corner-kick-only game with players moved home measured 1.0-1.4 cores in two runs of
`benchmarks/bench_rcss.py` (server, teams and trainer), because the agents wait on each
other in synch mode. Synch mode never misses a cycle, it only runs slower when cores are
short, so mild oversubscription costs nothing and fills the cores one game leaves idle:
the number of games is the cores divided by the cores a game uses, rounded up
(benchmarks/bench_rcss.py measures corners per minute per count: on 2 cores 180 for one
game, 220 for two, 230 for three).
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec

from cornerfarm.common.campaign.model import Backend
from cornerfarm.common.errors import BackendError, GameFailedError

if TYPE_CHECKING:
    from collections.abc import Callable

    from cornerfarm.common.campaign.model import Campaign
    from cornerfarm.common.messages import Job
    from cornerfarm.worker.backends.base import GameOutcome

    Play = Callable[[Job, Path], GameOutcome]
    """A real game's play: the backend's `play`."""

log = logging.getLogger(__name__)

CORES_PER_GAME = 1.2
"""Cores one corner-kick-only game of two helios-base teams, trainer included, keeps busy."""


def available_cores() -> int:
    """Cores this process may run on (its affinity mask, not the machine's total)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def auto_slots(cores: int | None = None, cores_per_game: float = CORES_PER_GAME) -> int:
    """Concurrent games that keep `cores` busy: ceil(cores / cores_per_game), at least 1."""
    n = available_cores() if cores is None else cores
    if n < 1 or cores_per_game <= 0:
        return 1
    return max(1, math.ceil(n / cores_per_game - 1e-9))


PROBE_CORNERS = 3
"""Corner kicks of the probe game `measured_slots` plays."""
PROBE_ATTEMPTS = 3
"""Probe games tried before `--slots auto` gives up."""


def slots_for(cores: int, cpu_s: float, wall_s: float) -> int:
    """Games to run at once when one game used `cpu_s` of CPU in `wall_s` seconds."""
    if wall_s <= 0 or cpu_s <= 0:
        return auto_slots(cores)
    return auto_slots(cores, max(cpu_s / wall_s, 0.05))


def measured_slots(job: Job, workdir: Path, play: Play) -> tuple[int, float]:
    """(slots, cores one game used) from a probe game of `job` played by `play`,
    PROBE_CORNERS corner kicks long: the server's, the players', the coaches' and the
    trainer's CPU."""
    from cornerfarm.worker.rcss.cpu import game_cpu_s

    probe = msgspec.structs.replace(job, corner_kicks=PROBE_CORNERS, job_id="slots-probe")
    started = time.monotonic()
    outcome = play(probe, workdir)
    wall = time.monotonic() - started
    cpu = game_cpu_s(outcome.provenance)
    return slots_for(available_cores(), cpu, wall), cpu / wall if wall > 0 else 0.0


def campaign_slots(campaign: Campaign | None, play: Play) -> int:
    """`--slots auto` for real games: measured from a probe game of the campaign's when
    it is a real-games campaign, else the ratio above."""
    if campaign is None or campaign.backend != Backend.RCSS:
        slots = auto_slots()
        log.info("worker: --slots auto: %d (cores / 1.2; give --campaign to measure)", slots)
        return slots
    from cornerfarm.common.campaign.jobs import probe_jobs

    job = msgspec.structs.replace(probe_jobs(campaign)[0], attempt=1)
    failures: list[str] = []
    for attempt in range(1, PROBE_ATTEMPTS + 1):
        with tempfile.TemporaryDirectory(prefix="cornerfarm-slots-") as tmp:
            try:
                slots, cores = measured_slots(job, Path(tmp), play)
                break
            except GameFailedError as exc:  # a busy machine's start-up: try again
                failures.append(str(exc))
                log.warning("worker: --slots auto: probe game %d of %d failed: %s",
                            attempt, PROBE_ATTEMPTS, exc)  # fmt: skip
    else:
        guess = auto_slots()
        raise BackendError(
            f"--slots auto could not measure a probe game of the campaign ({PROBE_ATTEMPTS} "
            f"tries; last: {failures[-1]}); give --slots N instead (N = {guess} is "
            f"cores / {CORES_PER_GAME} here)"
        )
    log.info(
        "worker: --slots auto: %d (a probe game kept %.2f cores busy; %d cores here)",
        slots,
        cores,
        available_cores(),
    )
    return slots
