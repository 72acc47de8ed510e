"""Helpers for farm tests: free ports, campaign files, real coordinator and worker processes."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import yaml
import zenoh

from cornerfarm.cli.local_farm import cornerfarm_command, worker_args
from cornerfarm.cli.local_farm import free_port as free_port  # the tests take it from here
from cornerfarm.common import messages as m
from cornerfarm.common.bus import reply_payload
from cornerfarm.coordinator.store import Store


def write_campaign(
    directory: Path,
    port: int,
    *,
    duration_s: float = 0.0,
    rates: dict[str, dict[str, float]] | None = None,
    decision: dict | None = None,
    lease_s: float = 30.0,
    extra: dict | None = None,
    backend_params: dict | None = None,
) -> Path:
    """A small two-cluster campaign with clear winners, listening on 127.0.0.1:port."""
    rates = rates or {
        "a1": {"F1": 0.15, "F2": 0.55},
        "a2": {"F1": 0.10, "F2": 0.50},
        "b1": {"F1": 0.60, "F2": 0.20},
    }
    clusters = {"a1": "A", "a2": "A", "b1": "B"}
    body = {
        "campaign": "farmtest",
        "seed": 7,
        "formations": [{"name": "F1"}, {"name": "F2"}],
        "backend": {
            "name": "synthetic",
            "params": {"duration_s": duration_s, **(backend_params or {})},
        },
        "games": {"corner_kicks": 37},
        "decision": {"block_games": 2, "max_games": 200, **(decision or {})},
        "bus": {"listen": [f"tcp/127.0.0.1:{port}"], "job_lease_s": lease_s},
        "store": {"path": str(directory / "farm.db")},
        "opponents": [
            {"name": n, "cluster": clusters.get(n, "A"), "true_rates": r} for n, r in rates.items()
        ],
        **(extra or {}),
    }
    path = directory / "campaign.yaml"
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


def cornerfarm(
    *args: str, log: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    """Start `cornerfarm ARGS` as a real process (its output to `log`; `env` on top of
    this process's environment)."""
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen(
        cornerfarm_command("-v", *args),
        stdout=out,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
    )


def start_worker(
    port: int, tmp: Path, name: str, *extra: str, env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    return cornerfarm(
        *worker_args(f"tcp/127.0.0.1:{port}", name, tmp, *extra),
        log=tmp / f"{name}.log",
        env=env,
    )


def wait_for(
    predicate: Callable[[], bool], timeout: float, what: str, interval: float = 0.05
) -> None:
    """Poll `predicate` until true; fail the test naming `what` after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def db_value(db: Path, sql: str, args: tuple = ()) -> object:
    """One value from the campaign database (read-only), or None if not there yet."""
    if not db.exists():
        return None
    try:
        store = Store.read_only(db)
    except Exception:
        return None
    try:
        row = store.conn.execute(sql, args).fetchone()
        return None if row is None else row[0]
    except Exception:
        return None
    finally:
        store.close()


INTERRUPTED = 130
"""The exit code of a coordinator stopped by a signal before its campaign ended."""


def stop(process: subprocess.Popen[bytes], sig: int = signal.SIGTERM, timeout: float = 20) -> int:
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, sig)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        return process.wait()


def association(db: Path) -> dict[str, str]:
    """cluster -> formation, as the campaign database holds the association table."""
    store = Store.read_only(db)
    try:
        return {row.cluster: row.formation for row in store.association()}
    finally:
        store.close()


def ledger_matches_posteriors(db: Path) -> bool:
    store = Store.read_only(db)
    try:
        posteriors = {key: v for key, v in store.posteriors().items() if v[0] > 0}
        return posteriors == store.ledger_sums()
    finally:
        store.close()


def start_coordinator(campaign: Path, tmp: Path, *extra: str) -> subprocess.Popen[bytes]:
    """A coordinator process on loopback, returned once it serves (see `serves_since`)."""
    log = tmp / "coordinator.log"
    start = log_end(log)
    process = cornerfarm("coordinator", str(campaign), *extra, log=log)
    wait_for(lambda: serves_since(log, start) or process.poll() is not None, 20, "the coordinator")
    assert process.poll() is None, log.read_text()
    return process


SERVING = re.compile(r"coordinator: campaign \S+ \((?:new|resumed)")
"""The line a coordinator logs once its queryables are declared (its start line)."""


def log_end(log: Path) -> int:
    """Where `log` ends now: the lines of a process started next come after it."""
    return log.stat().st_size if log.exists() else 0


def serves_since(log: Path, start: int) -> bool:
    """Whether a coordinator logged, after byte `start` of `log`, that it serves.

    Its router listens a moment before its queryables are declared, so a port that
    accepts is not enough; and a restarted coordinator appends to the same log, so
    only what it wrote after `start` counts.
    """
    if not log.exists():
        return False
    with open(log, "rb") as f:
        f.seek(start)
        return SERVING.search(f.read().decode(errors="replace")) is not None


def logs(tmp: Path) -> str:
    """The tails of every log of a test, for an assertion's message."""
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp.glob("*.log")))


def result_for(job: m.Job, worker: str, k: int = 9) -> m.Result:
    """A successful result for a job, as its worker would report it: k of its corners."""
    n = job.corner_kicks
    return m.result_of(
        job, ok=True, n=n, k=k, outcomes={"goal": k, "captured": n - k}, worker=worker
    )


def ask(session: zenoh.Session, key: str, payload: bytes) -> list[bytes | None]:
    """The replies to one query: their payloads, None for an error reply.

    A session just opened may not have learnt the coordinator's queryables yet (its
    query then finds nobody and ends with no reply at once): asked again for up to 10 s.
    """
    deadline = time.monotonic() + 10.0
    while True:
        replies = [reply_payload(r) for r in session.get(key, payload=payload, timeout=10)]
        if replies or time.monotonic() > deadline:
            return replies
        time.sleep(0.1)


def run_to_the_end(campaign: Path, tmp: Path, port: int, workers: int = 2) -> None:
    """A coordinator and `workers` two-slot workers play the campaign; all exit 0."""
    coordinator = start_coordinator(campaign, tmp)
    started = [
        start_worker(port, tmp, f"w{i}", "--slots", "2", "--exit-when-done") for i in range(workers)
    ]
    assert coordinator.wait(timeout=120) == 0, logs(tmp)
    assert all(w.wait(timeout=60) == 0 for w in started), logs(tmp)


class JobsAnswerer:
    """Plays the coordinator's jobs queryable for a real worker: hands out `jobs`, as
    many as each request asks for (`extra` more to the first: a coordinator that does not
    keep to the request); collects every result a request carries, acking each with
    `status`."""

    def __init__(
        self, jobs: list[m.Job], status: m.AckStatus = m.AckStatus.FOLDED, extra: int = 0
    ) -> None:
        self.jobs, self.status, self.extra = list(jobs), status, extra
        self.results: queue.Queue[m.Result] = queue.Queue()

    def __call__(self, query: zenoh.Query) -> None:
        request = m.decode(query.payload.to_bytes(), m.JobRequest)
        acks = []
        for entry in request.results:
            result = m.result_from_dict(entry)
            self.results.put(result)
            acks.append(m.to_dict(m.ack_of(result.job_id, result.attempt, self.status)))
        handed = request.slots + self.extra
        self.extra = 0
        batch, self.jobs = [m.to_dict(j) for j in self.jobs[:handed]], self.jobs[handed:]
        query.reply(query.key_expr, m.encode(m.JobBatch(jobs=batch, acks=acks)))
        query.drop()
