"""Games the coordinator no longer needs: its StopGames messages, checked, and what they ask.

When a formation retires or a cluster is decided, the coordinator names the leased games
of it on the stop key, every second while any is leased. A worker drops such a job from
its backlog and stops its running game; either becomes a failed result marked `stopped`,
which the coordinator cancels (or re-issues, without counting a failure, for a job it
still needs). Anything else on the key is refused and counted, never acted on.
"""

from __future__ import annotations

import logging
import time
from collections import deque

from cornerfarm.common import messages
from cornerfarm.common.errors import DecodeError
from cornerfarm.worker.slot_pool import SlotPool

log = logging.getLogger("cornerfarm.worker.node")

MAX_STOP_BYTES = 64 * 1024
"""A StopGames of MAX_RENEWAL_JOBS jobs takes about 16 KiB; anything much larger is junk."""
WARN_EVERY_S = 10.0
"""Refusals are logged at most this often (a flood must not flood the log)."""
STOPPED_REASON = "stopped: the coordinator no longer needs this game"

GameKey = tuple[str, int]
"""(job_id, attempt)."""


class StopOrders:
    """The stop requests a worker has received and acted on, and those it refused."""

    def __init__(self) -> None:
        self.refused = 0
        self.stopping: set[GameKey] = set()
        """Running games this worker stopped: their slot's death is a stopped result."""
        self._warned_at = float("-inf")

    def named(self, body: bytes | int) -> list[tuple[str, str, int]]:
        """The games (campaign, job_id, attempt) a message on the stop key names, or []
        when it is refused (`body` is the payload, or its size when it was too large to
        be handed on)."""
        if isinstance(body, int) or len(body) > MAX_STOP_BYTES:
            size = body if isinstance(body, int) else len(body)
            self._refuse(f"{size} bytes (at most {MAX_STOP_BYTES})")
            return []
        try:
            stop = messages.decode(body, messages.StopGames)
        except DecodeError as exc:
            self._refuse(str(exc))
            return []
        return [(stop.campaign, job_id, attempt) for job_id, attempt in stop.jobs]

    def apply(
        self, body: bytes | int, backlog: deque[messages.Job], slots: SlotPool, worker: str
    ) -> list[messages.Result]:
        """Stop the games a message names that this worker holds: a job waiting in the
        backlog is answered at once (the results returned), a running game is stopped and
        answered when its slot dies; games it does not hold are none of its business."""
        named = set(self.named(body))
        if not named:
            return []
        answers = []
        for job in [j for j in backlog if (j.campaign, j.job_id, j.attempt) in named]:
            backlog.remove(job)
            answers.append(
                messages.result_of(
                    job, ok=False, n=0, k=0, outcomes={}, worker=worker,
                    reason=STOPPED_REASON, stopped=True,
                )
            )  # fmt: skip
            log.info("worker %s: %s attempt %d dropped: %s", worker, job.job_id, job.attempt,
                     STOPPED_REASON)  # fmt: skip
        for job in slots.jobs():
            key = (job.job_id, job.attempt)
            ours = (job.campaign, *key) in named
            if ours and key not in self.stopping and slots.stop_game(*key):
                self.stopping.add(key)
                log.info("worker %s: stopping %s attempt %d: %s", worker, job.job_id,
                         job.attempt, STOPPED_REASON)  # fmt: skip
        return answers

    def was_stopped(self, key: GameKey) -> bool:
        """Whether this worker stopped the game `key` (asked once per game's end)."""
        if key in self.stopping:
            self.stopping.discard(key)
            return True
        return False

    def _refuse(self, reason: str) -> None:
        self.refused += 1
        now = time.monotonic()
        if now - self._warned_at >= WARN_EVERY_S:
            self._warned_at = now
            log.warning(
                "worker: refused a message on the stop key (%d so far): %s", self.refused, reason
            )
