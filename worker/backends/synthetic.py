"""The synthetic backend: a game is n Bernoulli corner kicks at the campaign's true rate.

For demos, tests and benchmarks of the farm itself, and for the paper's system
validation on the real farm. Seeded by the job, so a job replays identically.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from cornerfarm.common import __version__
from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.model import Backend, Campaign
from cornerfarm.common.campaign.synthetic_spec import SYNTHETIC_FAILURES
from cornerfarm.common.errors import BackendError, GameFailedError
from cornerfarm.common.messages import Job
from cornerfarm.common.stats.draws import game_successes
from cornerfarm.worker.backends.base import GameOutcome

log = logging.getLogger(__name__)


def _dispersion(params: dict[str, Any]) -> float:
    value = params.get("dispersion", 1.0)
    if not isinstance(value, int | float) or isinstance(value, bool) or value < 1.0:
        raise BackendError(f"synthetic games need a dispersion >= 1, got {value!r}")
    return float(value)


class SyntheticBackend:
    """Binomial(corner_kicks, true_rate) successes, after an optional simulated duration."""

    name = Backend.SYNTHETIC

    def version(self) -> str:
        return f"cornerfarm-synthetic {__version__}"

    def missing(self, params: dict[str, Any]) -> list[str]:
        return []

    def auto_slots(self, campaign: Campaign | None) -> int:
        """One game per core: a synthetic game is a draw and an optional sleep."""
        slots = os.cpu_count() or 1
        log.info("worker: --slots auto: %d for synthetic games (one per core)", slots)
        return slots

    def pins(self, job: Job) -> dict[str, str]:
        """What its games are played with: this game model."""
        return {pins.SYNTHETIC: self.version()}

    def play(self, job: Job, workdir: Path) -> GameOutcome:
        rate = job.params.get("true_rate")
        if not isinstance(rate, int | float) or not 0.0 <= rate <= 1.0:
            raise BackendError(
                f"job {job.job_id}: synthetic games need a true_rate in [0, 1], got {rate!r}"
            )
        duration = float(job.params.get("duration_s", 0.0))
        # An opponent entry's own fail_rate (a team that crashes) overrides the backend's.
        fail_rate = float(job.opponent_spec.get("fail_rate", job.params.get("fail_rate", 0.0)))
        rng = np.random.default_rng([job.seed, job.attempt])
        if duration > 0:
            time.sleep(duration)
        if fail_rate > 0 and rng.random() < fail_rate:
            raise GameFailedError(f"simulated failure (fail_rate {fail_rate})")
        n = job.corner_kicks
        k = game_successes(np.random.default_rng(job.seed), n, rate, _dispersion(job.params))
        success = job.success[0] if job.success else "goal"
        failure = next(name for name in SYNTHETIC_FAILURES if name not in job.success)
        return GameOutcome(
            n=n,
            k=k,
            outcomes={success: k, failure: n - k},
            provenance={
                "true_rate": rate,
                "duration_s": duration,
                "pins": self.pins(job),
            },
        )
