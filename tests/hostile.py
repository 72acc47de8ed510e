"""A hostile client: floods a farm's job, result, renewal and state keys with bad messages.

Run as a script (`python tests/hostile.py --connect EP --count N --out FILE`). The mix
is drawn from a seeded generator: bytes that are not msgpack, msgpack that is not a
message, messages of the wrong type or schema, fields missing, mistyped or unknown,
nesting bombs, lengths that lie, messages over the size limit, results forged for jobs
never leased to the sender, impossible counts, another campaign, renewals of other
workers' jobs, oversized renewals, a few job requests from a worker that takes jobs and
never plays them (their leases must run out), and range attacks: well-typed messages
with a field at or past its bound (counts beyond the job, outcomes that do not add up,
names too long, NaN provenance, 4,097 slots, 1,025 renewal entries, worker states out of
range or under another worker's key). What a forger who knows a
running worker's name and job can do is out of scope here: that is what the bus's
authentication is for.

It writes what it sent, and how many the coordinator visibly refused, as JSON.
"""

from __future__ import annotations

import argparse
import json
import random
import re
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import MSGPACK, BusConfig, open_session
from cornerfarm.common.keys import Keys

IN_FLIGHT = 32
"""Queries outstanding at once (the coordinator answers each, or holds it a moment)."""
OVERSIZED = 5
"""Messages over the coordinator's size limit (each is > 1 MiB)."""
GRABS = 5
"""Valid job requests from a worker that never plays what it takes."""

Maker = Callable[[random.Random], bytes]


def _pack(body: Any) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _result(rng: random.Random, **changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "schema": m.SCHEMA,
        "type": m.tag_of(m.Result),
        "job_id": f"j{rng.randrange(0, 200):07d}",
        "attempt": rng.randrange(1, 4),
        "campaign": "farmtest",
        "cluster": rng.choice(["A", "B"]),
        "formation": rng.choice(["F1", "F2"]),
        "opponent": rng.choice(["a1", "a2", "b1"]),
        "ok": True,
        "n": 37,
        "k": rng.randrange(0, 38),
        "outcomes": {"goal": 1},
        "worker": f"intruder-{rng.randrange(100)}",
        "reason": "",
        "provenance": {},
    }
    body.update(changes)
    return body


def _garbage(rng: random.Random) -> bytes:
    return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))


def _truncated(rng: random.Random) -> bytes:
    whole = _pack(_result(rng))
    return whole[: rng.randrange(1, len(whole))]


RESULT_MAKERS: dict[str, Maker] = {
    "garbage": _garbage,
    "truncated": _truncated,
    "not-a-map": lambda r: _pack(r.choice([[1, 2, 3], 42, "result", None, 3.5])),
    "wrong-schema": lambda r: _pack(_result(r, schema=r.choice([0, 2, "1", None]))),
    "wrong-type": lambda r: _pack(_result(r, type=r.choice(["job-request", "ack", "", 7]))),
    "missing-field": lambda r: _pack(
        {k: v for k, v in _result(r).items() if k != r.choice(["job_id", "n", "k", "worker"])}
    ),
    "mistyped-field": lambda r: _pack(
        _result(r, **r.choice([{"n": "37"}, {"k": 1.5}, {"outcomes": [1]}, {"ok": "yes"}]))
    ),
    "unknown-field": lambda r: _pack(_result(r, admin=True)),
    "unknown-job": lambda r: _pack(_result(r, job_id=f"x{r.randrange(10**9)}")),
    "not-leased-to-sender": lambda r: _pack(_result(r)),
    "impossible-counts": lambda r: _pack(_result(r, **r.choice([{"k": 99}, {"n": -1, "k": -1}]))),
    "other-campaign": lambda r: _pack(_result(r, campaign="someone-else")),
    "nesting-bomb": lambda r: b"\x91" * r.randrange(10_000, 100_000) + b"\xc0",
    "lying-length": lambda r: r.choice([b"\xdb\xff\xff\xff\xf0abc", b"\xdf\xff\xff\xff\xff\xa1a"]),
    "huge-string": lambda r: _pack(_result(r, reason="x" * r.randrange(10_000, 200_000))),
}

JOB_MAKERS: dict[str, Maker] = {
    "garbage": _garbage,
    "truncated": lambda r: _pack({"schema": 1, "type": "job-request", "worker": "i"})[:-3],
    "mistyped-request": lambda r: _pack(
        {"schema": 1, "type": "job-request", "worker": 5, "slots": "many", "backends": "x"}
    ),
    "negative-slots": lambda r: m.encode(m.JobRequest("intruder", -5, ["synthetic"])),
    "unknown-backend": lambda r: m.encode(m.JobRequest("intruder", 1, ["no-such-backend"])),
    "result-on-jobs-key": lambda r: _pack(_result(r)),
}

RENEW_MAKERS: dict[str, Maker] = {
    "garbage": _garbage,
    "mistyped-renewal": lambda r: _pack(
        {"schema": 1, "type": "lease-renewal", "worker": "i", "jobs": "all"}
    ),
    "others-jobs": lambda r: m.encode(
        m.LeaseRenewal("intruder", [[f"j{r.randrange(200):07d}", r.randrange(1, 4)]])
    ),
    "odd-entries": lambda r: _pack(
        {"schema": 1, "type": "lease-renewal", "worker": "i", "jobs": [[1], ["j", "x"], []]}
    ),
}

# Well-typed messages whose values are out of range: each field at or past its bound.
RANGE_RESULT_MAKERS: dict[str, Maker] = {
    "range-n-beyond-the-job": lambda r: _pack(
        _result(r, n=r.choice([38, 10_000, 10_001, 2**63 - 1]), k=0, outcomes={"goal": 0})
    ),
    "range-k-above-n": lambda r: _pack(_result(r, n=5, k=6, outcomes={"goal": 6})),
    "range-outcomes-not-adding-up": lambda r: _pack(
        _result(r, n=37, k=3, outcomes={"goal": 3, "captured": r.randrange(0, 30)})
    ),
    "range-negative-outcome": lambda r: _pack(_result(r, outcomes={"goal": -1})),
    "range-attempt": lambda r: _pack(_result(r, attempt=r.choice([0, -1, 2**63 - 1]))),
    "range-long-name": lambda r: _pack(_result(r, cluster="A" * r.randrange(129, 5000))),
    "range-long-reason": lambda r: _pack(_result(r, ok=False, reason="x" * 2001)),
    "range-provenance": lambda r: _pack(
        _result(r, provenance=r.choice([{"x": float("nan")}, {"x": "y" * 600_000}, {"b": b"\0"}]))
    ),
    "range-worker-name": lambda r: _pack(_result(r, worker=r.choice(["a/b", "w*", "", "a b"]))),
}
RANGE_JOB_MAKERS: dict[str, Maker] = {
    "range-slots": lambda r: m.encode(
        m.JobRequest("intruder", r.choice([4097, 2**31, 2**62, 2**63 - 1]), ["synthetic"])
    ),
    "range-many-backends": lambda r: m.encode(m.JobRequest("intruder", 1, ["synthetic"] * 17)),
    "range-many-results": lambda r: _pack(
        {
            "schema": 1,
            "type": "job-request",
            "worker": "i",
            "slots": 0,
            "backends": [],
            "results": [{}] * 1025,
        }
    ),
    "range-worker-name": lambda r: m.encode(m.JobRequest("x" * 129, 1, ["synthetic"])),
}
RANGE_RENEW_MAKERS: dict[str, Maker] = {
    "range-many-jobs": lambda r: m.encode(m.LeaseRenewal("intruder", [("j0000001", 1)] * 1025)),
    "range-attempt": lambda r: m.encode(m.LeaseRenewal("intruder", [("j0000001", 0)])),
}
RANGE_STATE_MAKERS: dict[str, Maker] = {
    "range-slots": lambda r: json.dumps(
        {"worker": "intruder", "state": "running", "slots": r.choice([4097, 2**53])}
    ).encode(),
    "range-state": lambda r: json.dumps(
        {"worker": "intruder", "state": "dancing", "slots": 1}
    ).encode(),
    "range-other-worker": lambda r: json.dumps(
        {"worker": "w1", "state": "stopped", "slots": 1}
    ).encode(),
}

MIX = (
    ("results", RESULT_MAKERS, 0.4),
    ("jobs", JOB_MAKERS, 0.2),
    ("renew", RENEW_MAKERS, 0.2),
    ("results", RANGE_RESULT_MAKERS, 0.1),
    ("jobs", RANGE_JOB_MAKERS, 0.04),
    ("renew", RANGE_RENEW_MAKERS, 0.03),
    ("state", RANGE_STATE_MAKERS, 0.03),
)
RANGE = "range-"
"""Kinds of well-typed messages whose values are out of range."""


class Flood:
    """Sends the messages, keeping at most IN_FLIGHT queries outstanding."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.session = session
        self.keys = keys
        self.slots = threading.Semaphore(IN_FLIGHT)
        self.lock = threading.Lock()
        self.sent: Counter[str] = Counter()
        self.refused = 0
        self.answered = 0

    def query(self, key: str, kind: str, payload: bytes) -> None:
        self.slots.acquire()
        self.sent[kind] += 1
        seen = {"refused": False}

        def on_reply(reply: zenoh.Reply) -> None:
            refused = reply.ok is None and "Timeout" not in _err_text(reply)
            if reply.ok is not None:
                try:
                    refused = m.decode(reply.ok.payload.to_bytes(), m.Ack).status in (
                        "rejected",
                        "duplicate",
                    )
                except Exception:  # a job batch or anything else: not a refusal
                    refused = False
            seen["refused"] = seen["refused"] or refused

        def on_done() -> None:
            with self.lock:
                self.answered += 1
                self.refused += seen["refused"]
            self.slots.release()

        self.session.get(
            key,
            zenoh.handlers.Callback(on_reply, on_done),
            payload=payload,
            timeout=5.0,
        )

    def put(self, key: str, kind: str, payload: bytes) -> None:
        self.sent[kind] += 1
        self.session.put(
            key, payload, encoding=MSGPACK, congestion_control=zenoh.CongestionControl.BLOCK
        )

    def wait(self) -> None:
        for _ in range(IN_FLIGHT):
            self.slots.acquire()


def _sender(payload: bytes) -> str:
    """The worker a message names, as the key it goes on names it (else 'intruder')."""
    body = m.peek(payload)
    worker = body.get("worker") if isinstance(body, dict) else None
    if isinstance(worker, str) and re.fullmatch(r"[A-Za-z0-9_.-]{1,128}", worker):
        return worker
    return "intruder"


def _err_text(reply: zenoh.Reply) -> str:
    try:
        return reply.err.payload.to_string()
    except Exception:
        return ""


def flood(bus: BusConfig, prefix: str, count: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    keys = Keys(prefix)
    started = time.monotonic()
    with open_session(bus) as session:
        f = Flood(session, keys)
        special = (
            [("results", "oversized", b"\x00" * ((1 << 20) + 1 + i)) for i in range(OVERSIZED)]
            + [
                ("jobs", "grab", m.encode(m.JobRequest(f"grabber-{i}", 1, ["synthetic"])))
                for i in range(GRABS)
            ]
            + [("renew", "oversized", b"\x00" * ((1 << 20) + 1 + i)) for i in range(OVERSIZED)]
        )
        positions = sorted(rng.sample(range(count), len(special)))
        planned = dict(zip(positions, special, strict=True))
        for i in range(count):
            if i in planned:
                where, kind, payload = planned[i]
            else:
                where, makers, _ = rng.choices(MIX, weights=[w for *_, w in MIX])[0]
                kind = rng.choice(sorted(makers))
                payload = makers[kind](rng)
            label = f"{where}:{kind}"
            sender = _sender(payload)
            if where == "renew":
                f.put(keys.renew(sender), label, payload)
            elif where == "state":
                f.put(keys.worker_state("intruder"), label, payload)
            else:
                key = keys.jobs(sender) if where == "jobs" else keys.results(sender)
                f.query(key, label, payload)
        f.wait()
    return {
        "total": sum(f.sent.values()),
        "queries": f.answered,
        "counted": f.refused,
        "seconds": round(time.monotonic() - started, 1),
        "kinds": dict(sorted(f.sent.items())),
        "range_attacks": sum(
            n for kind, n in f.sent.items() if kind.split(":")[1].startswith(RANGE)
        ),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True)
    parser.add_argument("--prefix", default="cornerfarm")
    parser.add_argument("--count", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--cfg", action="append", default=[], metavar="KEY:JSONVALUE")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    overrides = {}
    for pair in args.cfg:
        key, _, value = pair.partition(":")
        overrides[key] = json.loads(value)
    bus = BusConfig(mode="client", connect=(args.connect,), overrides=overrides)
    summary = flood(bus, args.prefix, args.count, args.seed)
    args.out.write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
