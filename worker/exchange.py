"""One round trip with the coordinator: what a job request carries, and what the worker
takes from its answer. Pure: the node sends, receives and logs."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from cornerfarm.common import messages
from cornerfarm.common.campaign.jobs import mismatch
from cornerfarm.common.campaign.model import Backend, Campaign
from cornerfarm.common.errors import DecodeError

T = TypeVar("T")

MAX_RESULTS_PER_REQUEST = 64


@dataclass
class Exchange:
    """The one job request in flight."""

    token: int
    sent: float
    results: list[messages.Result]
    wanted: int
    answered: bool = False
    finished: bool = False
    jobs: int = 0
    """Jobs taken from its answers so far (at most `wanted`)."""
    acked: set[tuple[str, int]] = field(default_factory=set)

    def take(
        self, jobs: Sequence[messages.Job], held: Sequence[messages.Job]
    ) -> tuple[list[messages.Job], list[tuple[messages.Job, str]]]:
        """The jobs of an answer this worker takes, and those it does not, with why: no
        more than it asked for in all (however many answers come), and none it holds
        already. A coordinator keeps to that; anything else is not played."""
        in_hand = {(j.job_id, j.attempt) for j in held}
        taken, not_taken = [], []
        for job in jobs:
            if (job.job_id, job.attempt) in in_hand:
                not_taken.append((job, "already in hand"))
            elif self.jobs >= self.wanted:
                not_taken.append((job, f"more jobs than the {self.wanted} asked for"))
            else:
                in_hand.add((job.job_id, job.attempt))
                self.jobs += 1
                taken.append(job)
        return taken, not_taken


def fitting(due: list[messages.Result]) -> list[messages.Result]:
    """The first results that fit one request: at most MAX_RESULTS_PER_REQUEST, and half
    the wire's message limit in all (results with a corner-by-corner provenance are large,
    and a request over the limit would be refused each time it was sent), at least one;
    at most one per (job, attempt), which is all an ack names."""
    out: list[messages.Result] = []
    size, named = 0, set()
    for result in due:
        if (result.job_id, result.attempt) in named:  # another campaign's: the next request
            continue
        size += len(messages.encode(result))
        if out and size > messages.MAX_MESSAGE_BYTES // 2:
            break
        out.append(result)
        named.add((result.job_id, result.attempt))
        if len(out) == MAX_RESULTS_PER_REQUEST:
            break
    return out


def refusal_of(
    job: messages.Job, backends: Sequence[Backend], campaign: Campaign | None
) -> tuple[str, bool] | None:
    """Why a worker of these backends (and this `--campaign`) will not play `job`, and
    whether that is because it is not a game of its campaign; None: it will."""
    if job.backend not in backends:
        return f"backend {str(job.backend)!r} is not one this worker runs", False
    try:  # what the game slot is handed (msgpack also carries bytes and odd keys)
        json.dumps(messages.job_to_dict(job))
    except (TypeError, ValueError) as exc:
        return f"its settings are not plain JSON: {exc}", False
    if campaign is not None:
        why = mismatch(campaign, job)
        if why is not None:
            return f"not a game of campaign {campaign.name!r}: {why}", True
    return None


def decoded_entries(
    entries: Sequence[Any], decode: Callable[[Any], T]
) -> tuple[list[T], list[DecodeError]]:
    """The entries of a batch that decode, and the errors of those that do not: a bad one
    is skipped alone (its job's lease runs out, its result is sent again), never the
    whole batch."""
    good, bad = [], []
    for entry in entries:
        try:
            good.append(decode(entry))
        except DecodeError as exc:
            bad.append(exc)
    return good, bad
