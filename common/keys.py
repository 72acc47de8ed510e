"""Every Zenoh key expression of the farm, named in one place.

All keys live under a prefix (default `cornerfarm`) so two farms can share a bus.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Keys:
    prefix: str = "cornerfarm"

    def jobs(self, worker: str) -> str:
        """Queryable (coordinator, on `jobs/*`): worker WORKER's JobRequest, answered with a
        JobBatch. The key names the worker, so that the bus's access control can let each
        worker host ask only under its own ids (`common/roster.py`)."""
        return f"{self.prefix}/jobs/{worker}"

    def results(self, worker: str) -> str:
        """Queryable (coordinator, on `results/*`): a Result delivered by WORKER, answered
        with an Ack once durably folded."""
        return f"{self.prefix}/results/{worker}"

    def renew(self, worker: str) -> str:
        """Subscriber (coordinator, on `renew/*`): WORKER's LeaseRenewal messages."""
        return f"{self.prefix}/renew/{worker}"

    @property
    def stop(self) -> str:
        """Subscriber (workers): StopGames from the coordinator, games nobody needs now."""
        return f"{self.prefix}/stop"

    def worker_token(self, worker: str) -> str:
        """Liveliness token of one worker."""
        return f"{self.prefix}/workers/{worker}"

    @property
    def worker_tokens(self) -> str:
        return f"{self.prefix}/workers/*"

    @property
    def progress_all(self) -> str:
        return f"{self.prefix}/progress/**"

    @property
    def progress_summary(self) -> str:
        """Campaign summary: games done, running, queued, rejected, games/hour, ETA."""
        return f"{self.prefix}/progress/summary"

    def progress_cluster(self, cluster: str) -> str:
        """Per cluster: its formations (games, n, k, mean, HDI, status) and decided pairs."""
        return f"{self.prefix}/progress/cluster/{cluster}"

    def progress_worker(self, worker: str) -> str:
        """Per worker: jobs running, games done, last seen."""
        return f"{self.prefix}/progress/worker/{worker}"

    def worker_state(self, worker: str) -> str:
        """Published by each worker: running | draining | stopped, its games and spool."""
        return f"{self.prefix}/progress/worker-state/{worker}"

    @property
    def table(self) -> str:
        """Queryable (coordinator): the association table."""
        return f"{self.prefix}/table"

    @property
    def select(self) -> str:
        """Queryable (coordinator --serve): the Selector (parameter team=NAME, or a JSON
        `SelectQuery` payload with the defence seen)."""
        return f"{self.prefix}/select"

    def select_live(self, team: str) -> str:
        """Published by `cornerfarm select --live`: the opponent's placement after each
        corner it defends (JSON). A name a key cannot hold becomes '_' there."""
        chunk = "".join("_" if c in "/*$#?" or c.isspace() else c for c in team) or "_"
        return f"{self.prefix}/select/live/{chunk}"


def worker_of_token(key: str) -> str:
    """The worker id at the end of a liveliness token key."""
    return key.rsplit("/", 1)[-1]
