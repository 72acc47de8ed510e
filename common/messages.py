"""Wire messages: one typed declaration per message, with the bounds of every field.

Every message travels as a msgpack map ``{"type": TAG, "schema": SCHEMA, **fields}``
(the worker's own state as JSON). Decoding (msgspec) checks the tag, the schema, and
each field's type and bounds: string and list lengths, integer ranges, enum members.
It raises DecodeError naming the field (``at `$.results[3]```) rather than return half a
message. Bounds that depend on a job, such as a result's counts within the job's corner
kicks, are the coordinator's (`coordinator/admission.py`); the campaign loader keeps a
campaign within these bounds, so every job it makes can travel.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta

from cornerfarm.common.errors import DecodeError
from cornerfarm.common.situations import HALF_LENGTH, HALF_WIDTH, Situation

SCHEMA = 1
MAX_MESSAGE_BYTES = 1 << 20
"""Messages larger than this are rejected before decoding (1 MiB)."""

MAX_NAME = 128
"""Job ids, campaign, cluster, formation, opponent, backend, outcome and worker names."""
MAX_TEXT = 2000
"""A failure's reason, as a worker reports it or a coordinator answers it."""
MAX_CORNER_KICKS = 10_000
"""Corner kicks in one job: counts in a result are at most this (and the job's own)."""
MAX_ATTEMPT = 1_000_000
MAX_SLOTS = 4096
"""No worker asks for more jobs at once (slots plus prefetch)."""
MAX_BACKENDS = 16
MAX_CARRIED_RESULTS = 1024
"""Results one job request may carry (a worker sends at most 64)."""
MAX_RENEWAL_JOBS = 1024
"""No worker plays more games at once than this."""
MAX_OUTCOMES = 64
"""Outcome kinds in one result (a real game knows about ten)."""
MAX_SPEC_KEYS = 256
"""Keys of a formation's, an opponent's or a backend's settings, and of a provenance."""
MAX_LEASE_S = 7 * 86_400.0
MAX_COUNTER = 2**53
"""Counters a worker reports of itself (games taken): exact in a JSON number."""

Name = Annotated[str, Meta(min_length=1, max_length=MAX_NAME)]
WorkerId = Annotated[str, Meta(min_length=1, max_length=MAX_NAME, pattern=r"^[^/*$#?\s]+$")]
"""A worker's id is one chunk of a key expression: no '/', wildcards or spaces."""
Text = Annotated[str, Meta(max_length=MAX_TEXT)]
Attempt = Annotated[int, Meta(ge=1, le=MAX_ATTEMPT)]
Count = Annotated[int, Meta(ge=0, le=MAX_CORNER_KICKS)]
Slots = Annotated[int, Meta(ge=0, le=MAX_SLOTS)]
Seed = Annotated[int, Meta(ge=-(2**63), le=2**63 - 1)]
Settings = Annotated[dict[str, Any], Meta(max_length=MAX_SPEC_KEYS)]
LEASE_TOKEN_HEX = 32
"""A lease token is 128 random bits, written as 32 lowercase hex digits."""
LeaseToken = Annotated[str, Meta(pattern=r"^[0-9a-f]{32}$")]
"""The secret of one leased attempt: only the worker it was handed to receives it, and a
result is folded only with the token of the attempt in force."""
NO_TOKEN = "0" * LEASE_TOKEN_HEX
"""The token of a job that was never leased (a worker's start-up probes, comparisons, a
game slot's copy of its job): no lease has it, so no result carrying it is folded."""
MAX_SPOTS = 16
"""Ball places of one job's set plays."""
Along = Annotated[float, Meta(ge=-HALF_LENGTH, le=HALF_LENGTH)]
Across = Annotated[float, Meta(ge=-HALF_WIDTH, le=HALF_WIDTH)]
Spots = Annotated[list[tuple[Along, Across]], Meta(max_length=MAX_SPOTS)]
Entries = Annotated[list[dict[str, Any]], Meta(max_length=MAX_CARRIED_RESULTS)]
"""Result or Ack maps inside another message: each is decoded on its own, so that one
bad entry is refused alone."""


class _Message(
    msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag_field="type", kw_only=True
):
    schema: Literal[1] = SCHEMA
    """A message of another schema version is refused (its value is not 1)."""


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
    """Final: the result can never be folded; the worker drops it from its spool."""
    CANCELLED = "cancelled"
    """The game was stopped because nobody needs it any more (its formation retired or
    its cluster decided while it ran): the job is cancelled, not re-issued."""
    WRONG_PROGRAMS = "wrong-programs"
    """Final: the game was played with programs, formation files or a server other than
    those the campaign pins (the reason names the item and both values). The job goes to
    another worker; this one takes no more games of the campaign."""


class JobRequest(_Message, tag="job-request"):
    """A worker asks for up to `slots` jobs it can run with one of `backends`.

    It may carry results too (Result maps): then one round trip delivers the games
    just played and fetches the next ones; the JobBatch answer holds their Acks.
    """

    worker: WorkerId
    slots: Slots
    backends: Annotated[list[Name], Meta(max_length=MAX_BACKENDS)]
    results: Entries = []
    hold: bool = True
    """The coordinator may hold the request until a job is queued (long poll). A worker
    whose games are still running says False: it must not wait to deliver their results."""


class _OfAGame(_Message):
    """Which game a message is about: one attempt at one job of one campaign, and the
    pairing it plays (a Job, and the Result of it)."""

    job_id: Name
    attempt: Attempt
    campaign: Name
    cluster: Name
    formation: Name
    opponent: Name


class Job(_OfAGame, tag="job"):
    """One set-play-only game: `formation` of ours against `opponent` of `cluster`, every
    set play a `situation` (corner kicks unless it says otherwise)."""

    seed: Seed
    corner_kicks: Annotated[int, Meta(ge=1, le=MAX_CORNER_KICKS)]
    success: Annotated[list[Name], Meta(min_length=1, max_length=MAX_OUTCOMES)]
    """Outcome names that count as a success (e.g. ["goal"])."""
    backend: Name
    lease_s: Annotated[float, Meta(gt=0, le=MAX_LEASE_S)]
    formation_spec: Settings = {}
    """How our team is launched with this formation (from the campaign)."""
    opponent_spec: Settings = {}
    """How the opponent team is launched (from the campaign)."""
    params: Settings = {}
    """Backend settings from the campaign (e.g. the synthetic backend's true rate)."""
    lease_token: LeaseToken = NO_TOKEN
    """This attempt's secret, sent to the worker it is leased to and to nobody else: its
    Result carries it back. Never logged, published or shown."""
    situation: Situation = Situation.CORNER_KICK
    spots: Spots = []
    """Where its set plays are staged, attackers' frame, in turn (none: the referee's
    corners). Kept on the pitch here; which half and area the campaign loader checks."""


class JobBatch(_Message, tag="job-batch"):
    """The reply to a JobRequest: zero or more jobs, and whether the campaign is over."""

    jobs: Annotated[list[dict[str, Any]], Meta(max_length=MAX_SLOTS)]
    finished: bool = False
    acks: Entries = []
    """One Ack map per result the request carried, sent once their folds are durable."""
    refusal: Text = ""
    """Why the coordinator hands this worker no more games of its campaign (its programs
    differ from what the campaign pins, or it was excluded): the worker stops."""


class Result(_OfAGame, tag="result"):
    """What a worker reports for one attempt at one job."""

    ok: bool
    """False when the game did not count; `reason` says why and n = k = 0."""
    n: Count
    k: Count
    outcomes: Annotated[dict[Name, Count], Meta(max_length=MAX_OUTCOMES)]
    worker: WorkerId
    reason: Text = ""
    provenance: Settings = {}
    stopped: bool = False
    """The worker stopped this game because a StopGames message named it (ok is False)."""
    lease_token: LeaseToken = NO_TOKEN
    """The token its Job carried: the proof that it comes from the lease holder. Missing,
    it is NO_TOKEN, which no lease has: the result is refused."""


class Ack(_Message, tag="ack"):
    """The coordinator's reply to a Result, sent only once the fold is durable."""

    job_id: Name
    attempt: Attempt
    status: AckStatus
    """On the wire as its string."""
    reason: Text = ""


class LeaseRenewal(_Message, tag="lease-renewal"):
    """A worker says it is still playing these jobs, so their leases are extended."""

    worker: WorkerId
    jobs: Annotated[list[tuple[Name, Attempt]], Meta(max_length=MAX_RENEWAL_JOBS)]
    """[job_id, attempt] pairs."""


class StopGames(_Message, tag="stop-games"):
    """The coordinator no longer needs these games (their formation retired or their
    cluster is decided): a worker playing or holding one stops it and reports it failed,
    and its job is cancelled. Published again while any of them is still leased."""

    campaign: Name
    """Job ids are the campaign's own: two campaigns may share a prefix."""
    jobs: Annotated[list[tuple[Name, Attempt]], Meta(max_length=MAX_RENEWAL_JOBS)]
    """[job_id, attempt] pairs."""


class WorkerStatus(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """What a worker publishes of itself on `progress/worker-state/ID`, as JSON."""

    worker: WorkerId
    state: WorkerState
    slots: Slots
    running: Annotated[int, Meta(ge=0, le=MAX_SLOTS)] = 0
    spooled: Annotated[int, Meta(ge=0, le=MAX_COUNTER)] = 0
    jobs_taken: Annotated[int, Meta(ge=0, le=MAX_COUNTER)] = 0
    host: Annotated[str, Meta(max_length=255)] = ""


MAX_OBSERVED_CORNERS = 1000
"""Corners a Selector query may carry (a season of one opponent's corners)."""
X = Annotated[float, Meta(ge=-60.0, le=60.0)]
Y = Annotated[float, Meta(ge=-45.0, le=45.0)]
Corner = Annotated[list[tuple[X, Y]], Meta(min_length=1, max_length=11)]


class SelectQuery(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A Selector query's JSON payload: a team by name, optionally with what was seen of
    its defence: its defenders' positions at one or more corners (canonical corner frame:
    attacking towards +x, the corner on the y < 0 side), or its block distribution."""

    team: Name
    situation: Situation = Situation.CORNER_KICK
    """The set play whose formation is asked for; for one other than corners, `corners`
    holds the defenders at such set plays, relative to the ball (attackers' frame, the
    ball on the y <= 0 side: `common/opponents/distributions.py`)."""
    corners: Annotated[list[Corner], Meta(max_length=MAX_OBSERVED_CORNERS)] = []
    distribution: Annotated[list[Annotated[float, Meta(ge=0.0, le=11.0)]], Meta(max_length=64)] = []


Message = JobRequest | Job | JobBatch | Result | Ack | LeaseRenewal | StopGames
M = TypeVar("M", JobRequest, Job, JobBatch, Result, Ack, LeaseRenewal, StopGames)
MESSAGE_TYPES: tuple[type[_Message], ...] = (
    JobRequest,
    Job,
    JobBatch,
    Result,
    Ack,
    LeaseRenewal,
    StopGames,
)

_encoder = msgspec.msgpack.Encoder()
_decoders = {cls: msgspec.msgpack.Decoder(cls) for cls in MESSAGE_TYPES}
_status_decoder = msgspec.json.Decoder(WorkerStatus)


def cut(text: str) -> str:
    """`text` cut to what a reason field carries (MAX_TEXT characters)."""
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 1] + "…"


def ack_of(job_id: str, attempt: int, status: AckStatus, reason: str = "") -> Ack:
    """An Ack whose reason is cut to what the wire carries (a reason may quote a message)."""
    return Ack(job_id, attempt, status, cut(reason))


def check(message: Message) -> None:
    """Raise DecodeError unless `message` keeps its declaration's bounds (msgspec checks
    them only on decoding): what a sender checks before a message leaves."""
    _from_entry(to_dict(message), type(message))


def tag_of(cls: type[_Message]) -> str:
    """The message's name on the wire (its "type")."""
    tag = cls.__struct_config__.tag
    assert isinstance(tag, str)
    return tag


def encode(message: Message) -> bytes:
    """The msgpack bytes of `message`, with its type tag and schema."""
    return _encoder.encode(message)


def decode(data: bytes, expected: type[M]) -> M:
    """Decode `data` as a message of type `expected`, or raise DecodeError saying why."""
    return _decoded(_decoders[expected], data, f"{tag_of(expected)} message", "msgpack")


def _decoded(decoder: Any, data: bytes, what: str, form: str) -> Any:
    """`decoder`'s message in `data`, or DecodeError naming `what` and what went wrong."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError(f"{what} of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    try:
        return decoder.decode(data)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"{what}: {exc}") from exc
    except msgspec.DecodeError as exc:
        raise DecodeError(f"{what} is not {form}: {exc}") from exc
    except RecursionError as exc:
        raise DecodeError(f"{what} nested too deeply") from exc


def peek(data: bytes) -> Any:
    """Whatever msgpack `data` holds, unchecked (None if it is not msgpack): what a
    refusal may quote of a message that did not decode."""
    if len(data) > MAX_MESSAGE_BYTES:
        return None
    try:
        return msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return None


def _from_entry(body: Any, cls: type[M]) -> M:
    """A message from one map inside another, checked like any decoded message."""
    if not isinstance(body, dict):
        raise DecodeError(f"{tag_of(cls)} entry should be a map, got {type(body).__name__}")
    try:
        return msgspec.convert(body, cls)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"{tag_of(cls)} entry: {exc}") from exc
    except RecursionError as exc:
        raise DecodeError(f"{tag_of(cls)} entry nested too deeply") from exc


def job_from_dict(body: Any) -> Job:
    """A Job from one entry of JobBatch.jobs."""
    return _from_entry(body, Job)


def result_from_dict(body: Any) -> Result:
    """A Result from one entry of JobRequest.results."""
    return _from_entry(body, Result)


def ack_from_dict(body: Any) -> Ack:
    """An Ack from one entry of JobBatch.acks."""
    return _from_entry(body, Ack)


def to_dict(message: Message) -> dict[str, Any]:
    """Field name -> value (an entry of another message). Values are plain data already.
    A Result's `stopped` goes only when true: a coordinator that predates the field
    (which forbids unknown fields) still reads every result it can have asked for."""
    body = msgspec.structs.asdict(message)
    if isinstance(message, Result) and not message.stopped:
        del body["stopped"]
    return body


def job_to_dict(job: Job) -> dict[str, Any]:
    return to_dict(job)


def encode_status(status: WorkerStatus) -> bytes:
    return msgspec.json.encode(status)


def decode_status(data: bytes) -> WorkerStatus:
    """A worker's published state, or DecodeError saying why not."""
    status: WorkerStatus = _decoded(_status_decoder, data, "worker state", "JSON")
    return status


_select_decoder = msgspec.json.Decoder(SelectQuery)


def decode_select(data: bytes) -> SelectQuery:
    """A Selector query's payload, or DecodeError saying why not."""
    query: SelectQuery = _decoded(_select_decoder, data, "select query", "JSON")
    return query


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
    stopped: bool = False,
) -> Result:
    """The Result of one attempt at `job`: the job's identity, the game's counts.

    A long reason (a program's last words) is cut to what the wire carries."""
    return Result(
        job_id=job.job_id,
        attempt=job.attempt,
        lease_token=job.lease_token,
        campaign=job.campaign,
        cluster=job.cluster,
        formation=job.formation,
        opponent=job.opponent,
        ok=ok,
        n=n,
        k=k,
        outcomes=outcomes,
        worker=worker,
        reason=cut(reason),
        provenance=provenance or {},
        stopped=stopped,
    )
