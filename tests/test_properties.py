"""Property tests at the trust boundary: a real coordinator process, real Zenoh on loopback.

Hypothesis writes well-typed messages of every kind the coordinator takes (job requests,
results alone or carried in a request, lease renewals, worker states) with boundary and
out-of-range values: integers at and past each bound up to msgpack's 64 bits, names of
every length, empty and oversized lists and maps, any JSON-like provenance, NaN. After
each batch the coordinator must still be up; at the end, real workers finish the
campaign and its table is the undisturbed one, and the ledger holds only possible games.

On the fold path, a prober holding real leases sends results with drawn counts: one is
folded exactly when an independent oracle (below) says its counts are possible, and
otherwise counted as a failed game (so a pairing that only yields impossible results is
settled after `games.retry_limit` attempts, set high here).
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cornerfarm.common import messages as m
from cornerfarm.common.bus import JSON, BusConfig, open_session, reply_payload
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.store import Store

from .farmkit import (
    INTERRUPTED,
    ask,
    association,
    db_value,
    free_port,
    ledger_matches_posteriors,
    logs,
    start_coordinator,
    start_worker,
    stop,
    write_campaign,
)

EXPECTED = {"A": "F2", "B": "F1"}
CORNERS = 37
KEYS = Keys()
SETTINGS = settings(
    max_examples=120,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# -- values at and past every bound ------------------------------------------------------
BOUNDARY_INTS = [
    -(2**63),
    -1,
    0,
    1,
    2,
    CORNERS - 1,
    CORNERS,
    CORNERS + 1,
    m.MAX_CORNER_KICKS,
    m.MAX_CORNER_KICKS + 1,
    m.MAX_SLOTS,
    m.MAX_SLOTS + 1,
    m.MAX_ATTEMPT + 1,
    2**31,
    2**53 + 1,
    2**63 - 1,
    2**64 - 1,
]
ints = st.one_of(st.sampled_from(BOUNDARY_INTS), st.integers(-(2**63), 2**64 - 1))
small_ints = st.one_of(st.sampled_from([-1, 0, 1, 2, 3, 37, 38]), st.integers(-5, 40))
REAL_NAMES = [
    "A", "B", "F1", "F2", "a1", "a2", "b1", "farmtest", "goal", "captured", "missed", "other",
    "synthetic",
]  # fmt: skip
names = st.one_of(
    st.sampled_from(REAL_NAMES),
    st.sampled_from(["", "x" * m.MAX_NAME, "x" * (m.MAX_NAME + 1), "a/b", "w*", "two words"]),
    st.text(max_size=m.MAX_NAME + 4),
)
job_ids = st.one_of(st.builds("j{:07d}".format, st.integers(0, 60)), names)
json_like = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.floats(allow_nan=True, allow_infinity=True),
        ints,
        st.text(max_size=30),
        st.binary(max_size=8),
    ),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
outcomes = st.dictionaries(names, st.one_of(small_ints, ints), max_size=5)


# Results come from forgers ("f-...") and job requests from grabbers ("g-..."): a
# stranger never holds the lease of a job whose result it forges, so nothing a stranger
# sends can be folded (the fold path is the prober's test below).
def _results(workers: st.SearchStrategy[str]) -> st.SearchStrategy[dict[str, Any]]:
    return st.fixed_dictionaries(
        {
            "job_id": job_ids,
            "attempt": st.one_of(small_ints, ints),
            "campaign": st.sampled_from(["farmtest", "other", ""]),
            "cluster": names,
            "formation": names,
            "opponent": names,
            "ok": st.booleans(),
            "n": st.one_of(small_ints, ints),
            "k": st.one_of(small_ints, ints),
            "outcomes": outcomes,
            "worker": workers,
        },
        optional={"reason": st.text(max_size=m.MAX_TEXT + 10), "provenance": json_like},
    )


forged_results = _results(st.one_of(st.just(""), names.map("f-{}".format)))
grabbers = st.one_of(st.just(""), names.map("g-{}".format))
requests = st.fixed_dictionaries(
    {
        "worker": grabbers,
        "slots": st.one_of(st.sampled_from([0, 1, 2]), ints),
        "backends": st.lists(names, max_size=m.MAX_BACKENDS + 2),
        "results": st.lists(forged_results, max_size=3),
        "hold": st.just(False),  # a held request only waits; it is no bound
    }
)
renewals = st.fixed_dictionaries(
    {
        "worker": st.one_of(st.just("honest"), grabbers),
        "jobs": st.lists(st.lists(st.one_of(job_ids, ints), max_size=3), max_size=6),
    }
)
states = st.fixed_dictionaries(
    {
        "worker": grabbers,
        "state": st.one_of(st.sampled_from([s.value for s in m.WorkerState]), names),
        "slots": ints,
    },
    optional={"running": ints, "spooled": ints, "jobs_taken": ints, "host": names},
)
messages_of_every_kind = st.one_of(
    requests.map(lambda b: ("jobs", "job-request", b)),
    forged_results.map(lambda b: ("results", "result", b)),
    renewals.map(lambda b: ("renew", "lease-renewal", b)),
    states.map(lambda b: ("state", "", b)),
)


def _pack(tag: str, body: dict[str, Any]) -> bytes:
    return msgpack.packb({"type": tag, "schema": m.SCHEMA, **body}, use_bin_type=True)


def _send(session: zenoh.Session, batch: list[tuple[str, str, dict[str, Any]]]) -> int:
    """Send one batch at once; wait for every query's answer. Returns the error replies."""
    done = threading.Semaphore(0)
    errors = []
    queries = 0
    for where, tag, body in batch:
        worker = body.get("worker") if isinstance(body.get("worker"), str) else "x"
        chunk = worker if worker and not set(worker) & set("/*$#? ") else "stranger"
        if where == "state":
            session.put(KEYS.worker_state(chunk), json.dumps(body, default=str), encoding=JSON)
        elif where == "renew":
            session.put(KEYS.renew(chunk), _pack(tag, body))
        else:
            queries += 1
            key = KEYS.jobs(chunk) if where == "jobs" else KEYS.results(chunk)
            session.get(
                key,
                payload=_pack(tag, body),
                timeout=10,
                handler=zenoh.handlers.Callback(
                    lambda r: errors.append(reply_payload(r) is None), done.release
                ),
            )
    for _ in range(queries):
        assert done.acquire(timeout=15), "a query got no answer"
    return sum(errors)


def test_well_typed_messages_of_every_kind_leave_the_table_undisturbed(tmp_path: Path) -> None:
    port = free_port()
    campaign = write_campaign(tmp_path, port, lease_s=1.0)
    coordinator = start_coordinator(campaign, tmp_path)
    db = tmp_path / "farm.db"
    sent = {"messages": 0, "refused_in_reply": 0}
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:

            @SETTINGS
            @given(st.lists(messages_of_every_kind, min_size=1, max_size=8))
            def attack(batch: list[tuple[str, str, dict[str, Any]]]) -> None:
                sent["refused_in_reply"] += _send(session, batch)
                sent["messages"] += len(batch)
                assert coordinator.poll() is None, logs(tmp_path)

            attack()
            assert sent["messages"] >= SETTINGS.max_examples, sent  # every example was sent
            assert db_value(db, "SELECT COUNT(*) FROM ledger") == 0  # strangers fold nothing
        workers = [
            start_worker(port, tmp_path, f"w{i}", "--slots", "2", "--exit-when-done")
            for i in range(2)
        ]
        assert coordinator.wait(timeout=180) == 0, logs(tmp_path)
        assert all(w.wait(timeout=60) == 0 for w in workers), logs(tmp_path)
    finally:
        if coordinator.poll() is None:
            stop(coordinator)
    assert association(db) == EXPECTED
    assert ledger_matches_posteriors(db)
    _assert_only_possible_games(db)
    store = Store.read_only(db)
    try:
        assert store.rejection_count() >= sent["refused_in_reply"] > 0
    finally:
        store.close()


def _assert_only_possible_games(db: Path) -> None:
    store = Store.read_only(db)
    try:
        for entry in store.ledger():
            assert 0 <= entry.k <= entry.n <= CORNERS, entry
            assert sum(entry.outcomes.values()) == entry.n, entry
            assert entry.outcomes.get("goal", 0) == entry.k, entry
    finally:
        store.close()


# -- the fold path -----------------------------------------------------------------------
def possible(n: Any, k: Any, outcomes: dict[str, Any], provenance: Any) -> bool:
    """The oracle, written apart from the coordinator's checks: could one synthetic game
    of 37 corner kicks, success "goal", have produced these counts and this provenance?
    Such a game ends each corner as a goal, or else captured, missed or other."""

    def plain(value: Any) -> bool:
        if isinstance(value, float):
            return math.isfinite(value)
        if isinstance(value, dict):
            return all(isinstance(k, str) and plain(v) for k, v in value.items())
        if isinstance(value, list):
            return all(plain(v) for v in value)
        return value is None or isinstance(value, bool | int | str)

    counts = list(outcomes.values())
    return (
        0 <= k <= n <= CORNERS
        and all(isinstance(c, int) and c >= 0 for c in counts)
        and set(outcomes) <= {"goal", "captured", "missed", "other"}
        and len(outcomes) <= m.MAX_OUTCOMES
        and sum(counts) == n
        and outcomes.get("goal", 0) == k
        and isinstance(provenance, dict)
        and len(provenance) <= m.MAX_SPEC_KEYS
        and plain(provenance)
        and len(json.dumps(provenance)) <= 512 * 1024
        and all(-(2**63) <= v < 2**64 for v in _ints_in(provenance))
    )


def _ints_in(value: Any) -> list[int]:
    if isinstance(value, bool):
        return []
    if isinstance(value, int):
        return [value]
    if isinstance(value, dict):
        return [i for v in value.values() for i in _ints_in(v)]
    if isinstance(value, list):
        return [i for v in value for i in _ints_in(v)]
    return []


goal_counts = st.one_of(st.integers(0, CORNERS), small_ints)
counted = st.tuples(goal_counts, goal_counts, goal_counts).map(
    lambda t: {"n": t[0] + t[1], "k": t[0], "outcomes": {"goal": t[0], "captured": t[1]}}
)
drawn = st.fixed_dictionaries(
    {"n": st.one_of(small_ints, ints), "k": st.one_of(small_ints, ints), "outcomes": outcomes}
)


@pytest.mark.parametrize("where", ["results", "carried"])
def test_a_lease_holders_result_is_folded_exactly_when_its_counts_are_possible(
    tmp_path: Path, where: str
) -> None:
    port = free_port()
    # A cluster is decided after two folded games at the earliest (one per formation), so
    # with more clusters than half the examples the campaign cannot end under the prober.
    clusters = SETTINGS.max_examples // 2 + 4
    opponents = [
        {"name": f"o{i}", "cluster": f"C{i}", "true_rates": {"F1": 0.3, "F2": 0.3}}
        for i in range(clusters)
    ]
    campaign = write_campaign(
        tmp_path,
        port,
        lease_s=600.0,
        decision={"max_games": 2000, "mass": 0.9999},
        extra={
            "games": {"corner_kicks": CORNERS, "retry_limit": 100_000},
            "opponents": opponents,
        },
    )
    coordinator = start_coordinator(campaign, tmp_path)
    db = tmp_path / "farm.db"
    folded = [0]
    refused = [0]
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    try:
        with open_session(bus) as session:
            token = session.liveliness().declare_token(KEYS.worker_token("prober"))
            held: list[m.Job] = []

            def lease_one() -> m.Job:
                request = m.encode(m.JobRequest("prober", 1, ["synthetic"], hold=True))
                (body,) = ask(session, KEYS.jobs("prober"), request)
                assert body is not None
                jobs = m.decode(body, m.JobBatch).jobs
                assert jobs, "the campaign ran out of jobs"
                return m.job_from_dict(jobs[0])

            @SETTINGS
            @given(st.one_of(counted, drawn), st.one_of(st.just({}), json_like))
            def probe(counts: dict[str, Any], provenance: Any) -> None:
                # Taken out first, so that a failed example cannot leave the next one a
                # lease in an unknown state (shrinking replays examples).
                job = held.pop() if held else lease_one()
                body = {
                    **m.to_dict(m.result_of(job, ok=True, n=0, k=0, outcomes={}, worker="prober")),
                    **counts,
                    "provenance": provenance,
                }
                ack = _deliver(session, body, where)
                expected = possible(counts["n"], counts["k"], counts["outcomes"], provenance)
                assert coordinator.poll() is None, logs(tmp_path)
                if expected:
                    assert ack is not None and ack.status == m.AckStatus.FOLDED, (ack, body)
                    folded[0] += 1
                else:
                    # Refused: the lease holder's game counts as failed (its job is queued
                    # again, or cancelled if the prober's own results decided its
                    # cluster meanwhile), unless the message cannot even name its job.
                    failed = (m.AckStatus.RETRY, m.AckStatus.FAILED, m.AckStatus.CANCELLED)
                    assert ack is None or ack.status in failed, (ack, body)
                    if ack is None:  # not named, so the lease still stands
                        held.append(job)
                    refused[0] += 1
                assert db_value(db, "SELECT COUNT(*) FROM ledger") == folded[0]

            probe()
            token.undeclare()
        assert folded[0] >= 5 and refused[0] >= 5, (folded, refused)  # both ways were tried
    finally:
        assert stop(coordinator) == INTERRUPTED, logs(tmp_path)
    assert ledger_matches_posteriors(db)
    _assert_only_possible_games(db)


def _deliver(session: zenoh.Session, body: dict[str, Any], where: str) -> m.Ack | None:
    """The ack of one result, sent alone or inside a job request; None for an error reply
    (a message the coordinator could not even name a job for)."""
    if where == "results":
        (reply,) = ask(session, KEYS.results("prober"), _pack("result", body))
        return None if reply is None else m.decode(reply, m.Ack)
    request = _pack(
        "job-request", {"worker": "prober", "slots": 0, "backends": [], "results": [body]}
    )
    (reply,) = ask(session, KEYS.jobs("prober"), request)
    assert reply is not None
    acks = m.decode(reply, m.JobBatch).acks
    return m.ack_from_dict(acks[0]) if acks else None
