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
from dataclasses import dataclass, field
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


@dataclass(frozen=True)
class Ack:
    """The coordinator's reply to a Result, sent only once the fold is durable."""

    TYPE: ClassVar[str] = "ack"
    job_id: str
    attempt: int
    status: str
    """folded | duplicate | retry-scheduled | rejected"""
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


@functools.cache
def _schema_of(cls: type) -> tuple[dict[str, Any], tuple[dataclasses.Field, ...], frozenset[str]]:
    """Type hints, fields and known keys of a message class (computed once: hot path)."""
    fields = dataclasses.fields(cls)
    known = frozenset({"schema", "type", *(f.name for f in fields)})
    return typing.get_type_hints(cls), fields, known


def _build(cls: type[M], body: dict[str, Any]) -> M:
    hints, fields, known = _schema_of(cls)
    values: dict[str, Any] = {}
    for f in fields:
        if f.name not in body:
            has_default = (
                f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            )
            if has_default:
                continue
            raise DecodeError(f"{cls.TYPE} message lacks field {f.name!r}")
        value = body[f.name]
        if not _conforms(value, hints[f.name]):
            raise DecodeError(
                f"{cls.TYPE} field {f.name!r} should be {_describe(hints[f.name])}, "
                f"got {type(value).__name__}"
            )
        values[f.name] = value
    unknown = set(body) - known
    if unknown:
        raise DecodeError(f"{cls.TYPE} message has unknown fields {sorted(unknown)}")
    return cls(**values)


def _conforms(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_conforms(value, arg) for arg in typing.get_args(hint))
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if origin is list:
        (item,) = typing.get_args(hint)
        return isinstance(value, list) and all(_conforms(v, item) for v in value)
    if origin is dict:
        key_t, val_t = typing.get_args(hint)
        return isinstance(value, dict) and all(
            _conforms(k, key_t) and _conforms(v, val_t) for k, v in value.items()
        )
    return isinstance(value, hint)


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


def ack_from_dict(body: Any) -> Ack:
    if not isinstance(body, dict):
        raise DecodeError(f"ack entry should be a map, got {type(body).__name__}")
    return _build(Ack, body)


def to_dict(message: Message) -> dict[str, Any]:
    """Field name -> value. Values are plain msgpack-able data already: no deep copy."""
    _, fields, _ = _schema_of(type(message))
    return {f.name: getattr(message, f.name) for f in fields}
