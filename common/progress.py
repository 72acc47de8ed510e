"""The progress topics' messages: one declaration each, with the bounds of every field.

The coordinator publishes them as JSON on `progress/summary`, `progress/cluster/C` and
`progress/worker/W` (`coordinator/progress.py` builds them); the dashboards (`monitor`,
its web page, `--once --json`) read them. Anyone on an open bus can publish under these
keys, so a reader checks every sample against its declaration (`checked`): a stranger's
markup in a number, a list of no bound or a value out of range is refused, never shown.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

import msgspec
from msgspec import Meta

from cornerfarm.common.errors import DecodeError
from cornerfarm.common.messages import MAX_NAME, MAX_SLOTS, MAX_TEXT

MAX_COUNT = 10**12
"""Above any count, rate or duration in seconds a farm reaches."""
MAX_LISTED = 1024
"""Formations of a cluster, decided pairs, a worker's odd pairings: far above any campaign's."""
MAX_WORKERS = 4096
"""Workers a summary may name."""

Name = Annotated[str, Meta(max_length=MAX_NAME)]
Text = Annotated[str, Meta(max_length=MAX_TEXT)]
Count = Annotated[int, Meta(ge=0, le=MAX_COUNT)]
Amount = Annotated[float, Meta(ge=0.0, le=MAX_COUNT)]
"""A rate or a duration: finite, not negative."""
Share = Annotated[float, Meta(ge=0.0, le=1.0)]
Positive = Annotated[float, Meta(gt=0.0, le=MAX_COUNT)]
Evidence = Annotated[float, Meta(ge=-MAX_COUNT, le=MAX_COUNT)]


class _Body(msgspec.Struct, kw_only=True):
    """A progress sample: fields beyond these are not read."""


class Summary(_Body, kw_only=True):
    campaign: Name = ""
    games_done: Count = 0
    running: Count = 0
    queued: Count = 0
    failed: Count = 0
    rejected: Count = 0
    reissued: Count = 0
    workers: Count = 0
    slots: Count = 0
    games_per_hour: Amount = 0.0
    eta_s: Amount | None = None
    eta_budget_s: Amount | None = None
    eta_note: Annotated[str, Meta(max_length=200)] = ""
    """Why there is no eta_s (too little evidence yet), or what it rests on."""
    clusters_finished: Count = 0
    """Decided, and their per-team validation games (if any) folded."""
    clusters_decided: Count = 0
    clusters: Count = 0
    odd_workers: Annotated[list[Name], Meta(max_length=MAX_WORKERS)] = []
    finished: bool = False
    at: Amount | None = None


class FormationProgress(_Body, kw_only=True):
    formation: Name
    status: Name
    games: Count
    n: Count
    k: Count
    mean: Share
    hdi: Annotated[list[Share], Meta(min_length=2, max_length=2)]
    alpha: Positive
    beta: Positive


class DecidedPair(_Body, kw_only=True):
    better: Name = ""
    worse: Name = ""
    verdict: Name = ""
    detail: Text = ""


class AssociationView(_Body, kw_only=True):
    formation: Name
    mean: Share | None = None
    hdi: Annotated[list[Share], Meta(max_length=2)] = []
    ratio: Amount | None = None
    games: Count = 0
    reason: Text = ""


class ClusterProgress(_Body, kw_only=True):
    cluster: Name = ""
    finished: bool = False
    validation_pending: Count = 0
    formations: Annotated[list[FormationProgress], Meta(max_length=MAX_LISTED)]
    decided: Annotated[list[DecidedPair], Meta(max_length=MAX_LISTED)] = []
    association: AssociationView | None = None


class OddFlag(_Body, kw_only=True):
    """One pairing a worker is flagged odd on (`odd_workers.OddWorker.to_json`)."""

    worker: Name
    cluster: Name
    formation: Name
    opponent: Name
    games: Count
    rate: Share
    others_rate: Share
    log_evidence: Evidence
    threshold: Amount
    direction: Name


class WorkerProgress(_Body, kw_only=True):
    worker: Name = ""
    alive: bool = False
    state: Name | None = None
    slots: Count | None = None
    running: Annotated[list[Name], Meta(max_length=MAX_SLOTS)] = []
    done: Count | None = None
    corners: Count | None = None
    games_per_hour: Amount | None = None
    set_plays_per_minute: Amount | None = None
    """Its folds of the last minutes, as the summary's games_per_hour counts them."""
    last_seen_s: Amount | None = None
    odd: Annotated[list[OddFlag], Meta(max_length=MAX_LISTED)] = []
    refused: Text = ""


class WorkerStateView(_Body, kw_only=True):
    """What the dashboards take of a worker's own state (`messages.WorkerStatus`)."""

    worker: Name = ""
    state: Name | None = None
    spooled: Count | None = None


B = TypeVar("B", bound=_Body)


def checked(body: dict[str, Any], kind: type[B]) -> dict[str, Any]:
    """`body` with only the fields `kind` declares, once each has its type and bounds;
    DecodeError naming the field otherwise."""
    try:
        msgspec.convert(body, kind, strict=True)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"{kind.__name__}: {exc}") from exc
    declared = set(kind.__struct_fields__)
    return {name: value for name, value in body.items() if name in declared}


def to_json_body(message: _Body) -> dict[str, Any]:
    """A message as the plain JSON object the topic carries."""
    body: dict[str, Any] = msgspec.to_builtins(message)
    return body
