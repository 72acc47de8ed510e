"""A game slot's answer as the Result the worker delivers, and the coordinator's answer
to it (its Ack), as the worker's log tells them.

A slot answers with plain JSON (its game's outcome, or its death); the worker adds who
played it and where, says in its log how the game went, and spools the Result.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from cornerfarm.common import messages
from cornerfarm.common.situations import PLURALS
from cornerfarm.worker.stops import STOPPED_REASON

log = logging.getLogger("cornerfarm.worker.node")


def result_of_answer(
    job: messages.Job,
    answer: dict[str, Any],
    worker: str,
    host: str,
    started: float,
    stopped: bool = False,
) -> messages.Result:
    """The Result of `job` from its slot's `answer`; `stopped`: the worker stopped the game
    on a StopGames (the answer is then the slot's death)."""
    provenance = {
        **answer.get("provenance", {}),
        "worker": worker,
        "host": host,
        "backend": job.backend,
        "seed": job.seed,
        "wall_s": answer.get("wall_s"),
        "children_cpu_s": answer.get("children_cpu_s"),
    }
    ok = bool(answer.get("ok"))
    result = messages.result_of(
        job,
        ok=ok,
        n=int(answer.get("n", 0)) if ok else 0,
        k=int(answer.get("k", 0)) if ok else 0,
        outcomes={str(k): int(v) for k, v in answer.get("outcomes", {}).items()},
        worker=worker,
        reason=STOPPED_REASON if stopped else str(answer.get("reason", "")),
        provenance=provenance,
        stopped=stopped,
    )
    game = f"{job.job_id} (cluster {job.cluster}, {job.formation} against {job.opponent})"
    seconds = time.monotonic() - started
    if ok:
        log.info(
            "worker %s: game %s: %d of %d %s succeeded, %.1f s",
            worker, game, result.k, result.n, PLURALS[job.situation], seconds,
        )  # fmt: skip
    else:
        log.warning("worker %s: game %s failed after %.1f s: %s", worker, game, seconds,
                    result.reason)  # fmt: skip
    return result


def note_ack(worker: str, ack: messages.Ack, campaign: str) -> str | None:
    """Say in the log what became of a result; why the worker must stop, if it must (its
    game was played with other programs than the campaign pins)."""
    if ack.status == messages.AckStatus.WRONG_PROGRAMS:
        log.warning("worker %s: %s attempt %d refused: %s", worker, ack.job_id, ack.attempt,
                    ack.reason)  # fmt: skip
        return (
            f"its games are played with other programs than campaign {campaign!r} pins "
            f"({ack.reason})"
        )
    if ack.status == messages.AckStatus.REJECTED:
        log.error("worker %s: %s attempt %d refused for good, dropped from the spool: %s",
                  worker, ack.job_id, ack.attempt, ack.reason)  # fmt: skip
    elif ack.status not in (messages.AckStatus.FOLDED, messages.AckStatus.DUPLICATE):
        log.warning("worker %s: %s attempt %d %s: %s", worker, ack.job_id, ack.attempt,
                    ack.status, ack.reason)  # fmt: skip
    return None
