"""Wire messages: round trips, and every malformed or out-of-bounds input refused with a
DecodeError that names the field."""

from __future__ import annotations

import re
from typing import Any

import msgpack
import pytest

from cornerfarm.common import messages as m
from cornerfarm.common.errors import DecodeError

RESULT = m.Result(
    "j0000001", 1, "paper", "1", "F2", "T", True, 37, 5, {"goal": 5, "captured": 32}, "w1"
)
JOB = m.Job(
    "j1", 2, "c", "1", "F1", "T", 7, 37, ["goal"], "synthetic", 60.0, params={"true_rate": 0.2}
)


def test_round_trips() -> None:
    assert m.decode(m.encode(RESULT), m.Result) == RESULT
    request = m.JobRequest("w1", 4, ["synthetic"], results=[m.to_dict(RESULT)], hold=False)
    back = m.decode(m.encode(request), m.JobRequest)
    assert back == request and m.result_from_dict(back.results[0]) == RESULT
    ack = m.Ack("j1", 2, m.AckStatus.REJECTED, "no")
    assert m.decode(m.encode(ack), m.Ack).status is m.AckStatus.REJECTED
    renewal = m.LeaseRenewal("w1", [("j1", 2)])
    assert m.decode(m.encode(renewal), m.LeaseRenewal) == renewal
    status = m.WorkerStatus("w1", m.WorkerState.RUNNING, 4, running=2)
    assert m.decode_status(m.encode_status(status)) == status


def test_job_batch_carries_jobs() -> None:
    batch = m.decode(m.encode(m.JobBatch([m.job_to_dict(JOB)])), m.JobBatch)
    assert m.job_from_dict(batch.jobs[0]) == JOB


def test_the_wire_is_a_tagged_msgpack_map() -> None:
    body = msgpack.unpackb(m.encode(RESULT))
    assert body["type"] == "result" and body["schema"] == m.SCHEMA and body["n"] == 37


def _raw(cls: type, base: Any, **fields: object) -> bytes:
    body = {"schema": m.SCHEMA, "type": m.tag_of(cls), **m.to_dict(base)}
    body.update(fields)
    return msgpack.packb(body)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"\xc1\xc1not msgpack", "not msgpack"),
        (msgpack.packb([1, 2, 3]), "Expected `object`, got `array`"),
        (_raw(m.Result, RESULT, schema=99), "at `$.schema`"),
        (m.encode(m.Ack("j", 1, m.AckStatus.FOLDED)), "Invalid value 'ack' - at `$.type`"),
        (_raw(m.Result, RESULT, n="37"), "Expected `int`, got `str` - at `$.n`"),
        (_raw(m.Result, RESULT, ok=1), "Expected `bool`, got `int` - at `$.ok`"),
        (_raw(m.Result, RESULT, n=True), "got `bool` - at `$.n`"),
        (_raw(m.Result, RESULT, outcomes={"goal": "x"}), "at `$.outcomes[...]`"),
        (_raw(m.Result, RESULT, extra=1), "unknown field `extra`"),
        (b"\x00" * (m.MAX_MESSAGE_BYTES + 1), "exceeds"),
        # well typed, out of bounds
        (_raw(m.Result, RESULT, n=-1), ">= 0 - at `$.n`"),
        (_raw(m.Result, RESULT, k=m.MAX_CORNER_KICKS + 1), "at `$.k`"),
        (_raw(m.Result, RESULT, attempt=0), ">= 1 - at `$.attempt`"),
        (_raw(m.Result, RESULT, attempt=2**63), "at `$.attempt`"),
        (_raw(m.Result, RESULT, job_id=""), "length >= 1 - at `$.job_id`"),
        (_raw(m.Result, RESULT, cluster="x" * (m.MAX_NAME + 1)), "at `$.cluster`"),
        (_raw(m.Result, RESULT, reason="r" * (m.MAX_TEXT + 1)), "at `$.reason`"),
        (_raw(m.Result, RESULT, worker="a/b"), "at `$.worker`"),
        (_raw(m.Result, RESULT, worker="w*"), "at `$.worker`"),
        (_raw(m.Result, RESULT, outcomes={"goal": -3}), "at `$.outcomes[...]`"),
        (
            _raw(m.Result, RESULT, outcomes={f"o{i}": 0 for i in range(m.MAX_OUTCOMES + 1)}),
            "at `$.outcomes`",
        ),
        (
            _raw(m.Result, RESULT, provenance={str(i): i for i in range(m.MAX_SPEC_KEYS + 1)}),
            "at `$.provenance`",
        ),
    ],
)
def test_malformed_results_are_refused(data: bytes, expected: str) -> None:
    with pytest.raises(DecodeError) as info:
        m.decode(data, m.Result)
    assert expected in str(info.value)


REQUEST = m.JobRequest("w1", 4, ["synthetic"])


@pytest.mark.parametrize(
    ("fields", "at"),
    [
        ({"slots": -1}, "$.slots"),
        ({"slots": m.MAX_SLOTS + 1}, "$.slots"),
        ({"backends": ["b"] * (m.MAX_BACKENDS + 1)}, "$.backends"),
        ({"backends": [""]}, "$.backends[0]"),
        ({"results": [{}] * (m.MAX_CARRIED_RESULTS + 1)}, "$.results"),
        ({"results": [1]}, "$.results[0]"),
        ({"hold": "yes"}, "$.hold"),
        ({"worker": "two words"}, "$.worker"),
    ],
)
def test_job_requests_out_of_bounds_are_refused(fields: dict[str, Any], at: str) -> None:
    with pytest.raises(DecodeError, match=re.escape(f"at `{at}`")):
        m.decode(_raw(m.JobRequest, REQUEST, **fields), m.JobRequest)


@pytest.mark.parametrize(
    ("fields", "at"),
    [
        ({"corner_kicks": 0}, "$.corner_kicks"),
        ({"lease_s": 0.0}, "$.lease_s"),
        ({"lease_s": float("nan")}, "$.lease_s"),
        ({"seed": 2**64 - 1}, "$.seed"),
        ({"success": []}, "$.success"),
        ({"params": {str(i): 0 for i in range(m.MAX_SPEC_KEYS + 1)}}, "$.params"),
    ],
)
def test_jobs_out_of_bounds_are_refused(fields: dict[str, Any], at: str) -> None:
    with pytest.raises(DecodeError, match=re.escape(f"at `{at}`")):
        m.decode(_raw(m.Job, JOB, **fields), m.Job)


def test_renewals_out_of_bounds_are_refused() -> None:
    too_many = [["j", 1]] * (m.MAX_RENEWAL_JOBS + 1)
    for jobs, at in ((too_many, "$.jobs"), ([["j"]], "$.jobs[0]"), ([["j", 0]], "$.jobs[0][1]")):
        body = msgpack.packb({"type": "lease-renewal", "schema": 1, "worker": "w", "jobs": jobs})
        with pytest.raises(DecodeError, match=re.escape(f"at `{at}`")):
            m.decode(body, m.LeaseRenewal)


def test_missing_field_is_named() -> None:
    body = msgpack.packb({"schema": m.SCHEMA, "type": "ack", "job_id": "j", "attempt": 1})
    with pytest.raises(DecodeError, match="missing required field `status`"):
        m.decode(body, m.Ack)


def test_entries_inside_a_message_are_checked_alone() -> None:
    good, bad = m.to_dict(RESULT), {**m.to_dict(RESULT), "n": -5}
    request = m.decode(m.encode(m.JobRequest("w1", 1, ["x"], results=[good, bad])), m.JobRequest)
    assert m.result_from_dict(request.results[0]) == RESULT
    with pytest.raises(DecodeError, match=r"result entry: .* at `[$].n`"):
        m.result_from_dict(request.results[1])
    with pytest.raises(DecodeError, match="should be a map"):
        m.result_from_dict([1])


def test_worker_status_is_checked() -> None:
    for body, what in (
        (b'{"worker": "w", "state": "dancing", "slots": 1}', "$.state"),
        (b'{"worker": "w", "state": "running", "slots": 99999}', "$.slots"),
        (b'{"worker": "w", "state": "running", "slots": 1, "x": 1}', "unknown field"),
        (b"not json", "not JSON"),
    ):
        with pytest.raises(DecodeError, match=re.escape(what)):
            m.decode_status(body)


def test_a_long_reason_is_cut_to_what_the_wire_carries() -> None:
    result = m.result_of(
        JOB, ok=False, n=0, k=0, outcomes={}, worker="w1", reason="boom " * m.MAX_TEXT
    )
    assert len(result.reason) == m.MAX_TEXT
    assert m.decode(m.encode(result), m.Result) == result
