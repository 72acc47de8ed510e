"""Wire messages: frozen dataclasses of plain values, msgpack-encoded, schema-versioned.

Every message travels as a msgpack map ``{"schema": SCHEMA, "type": NAME, **fields}``.
Decoding checks the schema, the type tag and the type of every field, and raises
DecodeError rather than return half a message.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar, TypeVar

import msgpack

from cornerfarm.common.errors import DecodeError

SCHEMA = 1
MAX_MESSAGE_BYTES = 1 << 20
"""Messages larger than this are rejected before decoding (1 MiB)."""


@dataclass(frozen=True)
class JobRequest:
    """A worker asks for up to `slots` jobs it can run with one of `backends`.

    It may carry results too (Result maps): then one round trip delivers the games
    just played and fetches the next ones; the JobBatch answer holds their Acks.
    """

    TYPE: ClassVar[str] = "job-request"
    worker: str
    slots: int
    backends: list[str]
    results: list[dict[str, Any]] = field(default_factory=list)
    hold: bool = True
    """The coordinator may hold the request until a job is queued (long poll). A worker
    whose games are still running says False: it must not wait to deliver their results."""


@dataclass(frozen=True)
class Job:
    """One corner-kick-only game: `formation` of ours against `opponent` of `cluster`."""

    TYPE: ClassVar[str] = "job"
    job_id: str
    attempt: int
    campaign: str
    cluster: str
    formation: str
    opponent: str
    seed: int
    corner_kicks: int
    success: list[str]
    """Outcome names that count as a success (e.g. ["goal"])."""
    backend: str
    lease_s: float
    formation_spec: dict[str, Any] = field(default_factory=dict)
    """How our team is launched with this formation (from the campaign)."""
    opponent_spec: dict[str, Any] = field(default_factory=dict)
    """How the opponent team is launched (from the campaign)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Backend settings from the campaign (e.g. the synthetic backend's true rate)."""


@dataclass(frozen=True)
class JobBatch:
    """The reply to a JobRequest: zero or more jobs, and whether the campaign is over."""

    TYPE: ClassVar[str] = "job-batch"
    jobs: list[dict[str, Any]]
    finished: bool = False
    acks: list[dict[str, Any]] = field(default_factory=list)
    """One Ack map per result the request carried, sent once their folds are durable."""


@dataclass(frozen=True)
class Result:
    """What a worker reports for one attempt at one job."""

    TYPE: ClassVar[str] = "result"
    job_id: str
    attempt: int
    campaign: str
    cluster: str
    formation: str
    opponent: str
    ok: bool
    """False when the game did not count; `reason` says why and n = k = 0."""
    n: int
    k: int
    outcomes: dict[str, int]
    worker: str
    reason: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)


class WorkerState(StrEnum):
    """What a worker says of itself on `progress/worker-state/ID` (JSON)."""

    STARTING = "starting"
    RUNNING = "running"
    DRAINING = "draining"
    """Takes no new game; finishes and delivers the running ones."""
    DONE = "done"
    """Its coordinator's campaign is finished."""
    STOPPED = "stopped"


class AckStatus(StrEnum):
    """What became of a result."""

    FOLDED = "folded"
    DUPLICATE = "duplicate"
    """Folded before (a re-sent result): the worker may forget it too."""
    RETRY = "retry-scheduled"
    """The game failed and the job is queued again."""
    FAILED = "failed"
    """The game failed too often: the job is given up and its pairing flagged."""
    REJECTED = "rejected"


@dataclass(frozen=True)
class Ack:
    """The coordinator's reply to a Result, sent only once the fold is durable."""

    TYPE: ClassVar[str] = "ack"
    job_id: str
    attempt: int
    status: AckStatus
    """On the wire as its string."""
    reason: str = ""


@dataclass(frozen=True)
class LeaseRenewal:
    """A worker says it is still playing these jobs, so their leases are extended."""

    TYPE: ClassVar[str] = "lease-renewal"
    worker: str
    jobs: list[list[Any]]
    """[job_id, attempt] pairs."""


Message = JobRequest | Job | JobBatch | Result | Ack | LeaseRenewal
M = TypeVar("M", JobRequest, Job, JobBatch, Result, Ack, LeaseRenewal)
_BY_TYPE: dict[str, type] = {
    cls.TYPE: cls for cls in (JobRequest, Job, JobBatch, Result, Ack, LeaseRenewal)
}


def encode(message: Message) -> bytes:
    """The msgpack bytes of `message`, with schema and type tag."""
    body = {"schema": SCHEMA, "type": message.TYPE, **to_dict(message)}
    return msgpack.packb(body, use_bin_type=True)


def decode(data: bytes, expected: type[M]) -> M:
    """Decode `data` as a message of type `expected`, or raise DecodeError saying why."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError(
            f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit"
        )
    try:
        body = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for bad input
        raise DecodeError(f"not msgpack: {exc}") from exc
    if not isinstance(body, dict):
        raise DecodeError(f"expected a msgpack map, got {type(body).__name__}")
    if body.get("schema") != SCHEMA:
        raise DecodeError(f"expected schema {SCHEMA}, got {body.get('schema')!r}")
    if body.get("type") != expected.TYPE:
        raise DecodeError(f"expected a {expected.TYPE!r} message, got {body.get('type')!r}")
    return _build(expected, body)


Check = Callable[[Any], bool]


@dataclass(frozen=True)
class _FieldSpec:
    name: str
    hint: Any
    check: Check
    optional: bool
    convert: Callable[[Any], Any] | None = None
    """Enum fields: from the wire's string to the member."""


@functools.cache
def _schema_of(
    cls: type,
) -> tuple[tuple[_FieldSpec, ...], tuple[dataclasses.Field, ...], frozenset[str]]:
    """Field checks, fields and known keys of a message class (computed once: hot path)."""
    fields = dataclasses.fields(cls)
    hints = typing.get_type_hints(cls)
    specs = tuple(
        _FieldSpec(
            f.name,
            hints[f.name],
            _checker(hints[f.name]),
            f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING,
            _enum_of(hints[f.name]),
        )
        for f in fields
    )
    known = frozenset({"schema", "type", *(f.name for f in fields)})
    return specs, fields, known


def _build(cls: type[M], body: dict[str, Any]) -> M:
    specs, _, known = _schema_of(cls)
    values: dict[str, Any] = {}
    for spec in specs:
        if spec.name not in body:
            if spec.optional:
                continue
            raise DecodeError(f"{cls.TYPE} message lacks field {spec.name!r}")
        value = body[spec.name]
        if not spec.check(value):
            raise DecodeError(
                f"{cls.TYPE} field {spec.name!r} should be {_describe(spec.hint)}, "
                f"got {type(value).__name__}"
            )
        values[spec.name] = value if spec.convert is None else spec.convert(value)
    unknown = body.keys() - known
    if unknown:
        raise DecodeError(f"{cls.TYPE} message has unknown fields {sorted(unknown)}")
    return cls(**values)


@functools.cache
def _checker(hint: Any) -> Check:
    """A predicate for values of one type hint, built once per hint (the hot path checks
    every field of every message without asking `typing` again)."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return lambda value: True
    if origin in (typing.Union, types.UnionType):
        options = tuple(_checker(arg) for arg in typing.get_args(hint))
        return lambda value: any(check(value) for check in options)
    if hint is float:
        return lambda value: (
            type(value) is float or (isinstance(value, int | float) and not isinstance(value, bool))
        )
    if hint is int:
        return lambda value: (
            type(value) is int or (isinstance(value, int) and not isinstance(value, bool))
        )
    if _enum_of(hint) is not None:
        members = frozenset(m.value for m in hint)
        return lambda value: isinstance(value, str) and value in members
    if hint is str:
        return lambda value: isinstance(value, str)
    if origin is list:
        (item,) = typing.get_args(hint)
        check_item = _checker(item)
        if item is Any:
            return lambda value: isinstance(value, list)
        return lambda value: isinstance(value, list) and all(check_item(v) for v in value)
    if origin is dict:
        key_t, val_t = typing.get_args(hint)
        check_key, check_val = _checker(key_t), _checker(val_t)
        if val_t is Any:
            return lambda value: isinstance(value, dict) and all(check_key(k) for k in value)
        return lambda value: (
            isinstance(value, dict) and all(check_key(k) and check_val(v) for k, v in value.items())
        )
    return lambda value: isinstance(value, hint)


def _enum_of(hint: Any) -> type[StrEnum] | None:
    return hint if isinstance(hint, type) and issubclass(hint, StrEnum) else None


def _describe(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def job_from_dict(body: dict[str, Any]) -> Job:
    """A Job from one entry of JobBatch.jobs (checked like any decoded message)."""
    if not isinstance(body, dict):
        raise DecodeError(f"job entry should be a map, got {type(body).__name__}")
    return _build(Job, body)


def job_to_dict(job: Job) -> dict[str, Any]:
    return to_dict(job)


def result_from_dict(body: Any) -> Result:
    """A Result from one entry of JobRequest.results (checked like any decoded message)."""
    if not isinstance(body, dict):
        raise DecodeError(f"result entry should be a map, got {type(body).__name__}")
    return _build(Result, body)


def result_of(
    job: Job,
    *,
    ok: bool,
    n: int,
    k: int,
    outcomes: dict[str, int],
    worker: str,
    reason: str = "",
    provenance: dict[str, Any] | None = None,
) -> Result:
    """The Result of one attempt at `job`: the job's identity, the game's counts."""
    return Result(
        job_id=job.job_id,
        attempt=job.attempt,
        campaign=job.campaign,
        cluster=job.cluster,
        formation=job.formation,
        opponent=job.opponent,
        ok=ok,
        n=n,
        k=k,
        outcomes=outcomes,
        worker=worker,
        reason=reason,
        provenance=provenance or {},
    )


def ack_from_dict(body: Any) -> Ack:
    if not isinstance(body, dict):
        raise DecodeError(f"ack entry should be a map, got {type(body).__name__}")
    return _build(Ack, body)


def to_dict(message: Message) -> dict[str, Any]:
    """Field name -> value. Values are plain msgpack-able data already: no deep copy."""
    _, fields, _ = _schema_of(type(message))
    return {f.name: getattr(message, f.name) for f in fields}
