"""Wire messages: round trips, and every malformed input refused with DecodeError."""

from __future__ import annotations

import dataclasses

import msgpack
import pytest

from cornerfarm.common import messages as m
from cornerfarm.common.errors import DecodeError

RESULT = m.Result("j0000001", 1, "paper", "1", "F2", "T", True, 37, 5, {"goal": 5}, "w1")


def test_result_round_trip() -> None:
    assert m.decode(m.encode(RESULT), m.Result) == RESULT


def test_job_batch_carries_jobs() -> None:
    job = m.Job(
        "j1", 2, "c", "1", "F1", "T", 7, 37, ["goal"], "synthetic", 60.0, params={"true_rate": 0.2}
    )
    batch = m.decode(m.encode(m.JobBatch([m.job_to_dict(job)])), m.JobBatch)
    assert m.job_from_dict(batch.jobs[0]) == job


def _raw(**fields: object) -> bytes:
    body = {"schema": m.SCHEMA, "type": "result", **dataclasses.asdict(RESULT)}
    body.update(fields)
    return msgpack.packb(body)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"\xc1\xc1not msgpack", "not msgpack"),
        (msgpack.packb([1, 2, 3]), "expected a msgpack map"),
        (msgpack.packb({"schema": 99, "type": "result"}), "expected schema 1"),
        (m.encode(m.Ack("j", 1, "folded")), "expected a 'result' message"),
        (_raw(n="37"), "field 'n' should be int"),
        (_raw(ok=1), "field 'ok' should be bool"),
        (_raw(outcomes={"goal": "x"}), "field 'outcomes'"),
        (_raw(extra=1), "unknown fields ['extra']"),
        (b"\x00" * (m.MAX_MESSAGE_BYTES + 1), "exceeds"),
    ],
)
def test_malformed_messages_are_refused(data: bytes, expected: str) -> None:
    with pytest.raises(DecodeError, match=expected.replace("[", r"\[").replace("]", r"\]")):
        m.decode(data, m.Result)


def test_missing_field_is_named() -> None:
    body = msgpack.packb({"schema": m.SCHEMA, "type": "ack", "job_id": "j", "attempt": 1})
    with pytest.raises(DecodeError, match="lacks field 'status'"):
        m.decode(body, m.Ack)
