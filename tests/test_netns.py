"""Faults on separate hosts: a coordinator host and three worker hosts in network namespaces.

Every host is a namespace of its own joined to a bridge (tests/netnskit.py); shared
memory is off, so every message crosses a veth link. Workers use a 2 s link lease, and
the campaign a short job lease, so a cut link is noticed in seconds. Each scenario ends
by closing the books (tests/accounting.py): nothing lost, nothing doubled.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from cornerfarm.coordinator.store import Store

from . import netnskit, rcsskit
from .accounting import Books, books, record, spooled_results
from .farmkit import (
    INTERRUPTED,
    SERVING,
    association,
    db_value,
    log_end,
    serves_since,
    stop,
    wait_for,
    write_campaign,
)

REASON = netnskit.unavailable()
pytestmark = [
    pytest.mark.netns,
    pytest.mark.skipif(REASON is not None, reason=REASON or ""),
]

PORT = 7447
LEASE_MS = 2000
NO_SHM = "transport/shared_memory/enabled:false"
EXPECTED = {"A": "F2", "B": "F1"}
CLOSE_RATES = {"a1": {"F1": 0.30, "F2": 0.42}, "b1": {"F1": 0.45, "F2": 0.30}}
"""Formations closer together: a campaign of some 60 games rather than 10."""
EQUAL_RATES = {"a1": {"F1": 0.30, "F2": 0.30}, "b1": {"F1": 0.40, "F2": 0.40}}


@pytest.fixture
def lab():
    with netnskit.Lab(workers=3) as lab:
        yield lab
    assert netnskit.lab_names() == []


# -- a farm in the lab ----------------------------------------------------------------
def lab_campaign(tmp: Path, lab: netnskit.Lab, job_lease_s: float = 30.0, **kwargs) -> Path:
    bus = {
        "listen": [f"tcp/{lab.coordinator.address}:{PORT}"],
        "lease_ms": LEASE_MS,
        "job_lease_s": job_lease_s,
        "zenoh": {"transport/shared_memory/enabled": False},
    }
    extra = {**kwargs.pop("extra", {}), "bus": bus}
    return write_campaign(tmp, PORT, extra=extra, **kwargs)


def start_coordinator(
    lab: netnskit.Lab, campaign: Path, tmp: Path, *extra: str
) -> subprocess.Popen[bytes]:
    log = tmp / "coordinator.log"
    start = log_end(log)
    process = lab.coordinator.cornerfarm("coordinator", str(campaign), *extra, log=log)
    wait_for(
        lambda: serves_since(log, start) or process.poll() is not None,
        30,
        "the coordinator on its host",
    )
    assert process.poll() is None, log.read_text()
    return process


def start_worker(
    lab: netnskit.Lab, host: netnskit.Host, tmp: Path, name: str, *extra: str
) -> subprocess.Popen[bytes]:
    return host.cornerfarm(
        "worker",
        "--connect",
        f"tcp/{lab.coordinator.address}:{PORT}",
        "--id",
        name,
        "--lease-ms",
        str(LEASE_MS),
        "--cfg",
        NO_SHM,
        "--spool",
        str(tmp / f"spool-{name}.db"),
        "--workdir",
        str(tmp / f"games-{name}"),
        *extra,
        log=tmp / f"{name}.log",
    )


def logs(tmp: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp.glob("*.log")))


def coordinator_restarts(tmp: Path, planned: int = 1) -> int:
    """Coordinator starts beyond the planned ones (its log says each start)."""
    return len(SERVING.findall((tmp / "coordinator.log").read_text())) - planned


def close_books(tmp: Path) -> Books:
    """The campaign's books, which every scenario must close with nothing lost, nothing
    folded twice and no impossible fold."""
    worker_logs = [p for p in tmp.glob("*.log") if p.name != "coordinator.log"]
    result = books(tmp / "farm.db", worker_logs, tmp.glob("spool-*.db"))
    assert (result.lost, result.doubled, result.impossible) == (0, 0, 0), result
    return result


def record_scenario(
    tmp: Path,
    scenario: str,
    faults: int,
    result: Books,
    ended: str = "yes",
    planned: int = 1,
    **extra: object,
) -> None:
    """The scenario's row for scripts/reliability.py, with its unplanned coordinator starts."""
    record(
        scenario,
        faults,
        result,
        ended=ended,
        coordinator_restarts=coordinator_restarts(tmp, planned),
        **extra,
    )


def leased_to(db: Path, worker: str) -> str | None:
    value = db_value(db, "SELECT job_id FROM jobs WHERE state = 'leased' AND worker = ?", (worker,))
    return None if value is None else str(value)


# -- the scenarios --------------------------------------------------------------------
def test_sigkilled_worker_on_its_host_job_reissued_and_counted_once(lab, tmp_path: Path) -> None:
    campaign = lab_campaign(tmp_path, lab, duration_s=1.0)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path)
    w1, w2, w3 = lab.workers
    victim = start_worker(lab, w1, tmp_path, "victim", "--slots", "1")
    wait_for(lambda: leased_to(db, "victim") is not None, 30, "a job leased to victim")
    job = leased_to(db, "victim")
    os.killpg(victim.pid, signal.SIGKILL)
    victim.wait()
    wait_for(
        lambda: (
            db_value(db, "SELECT state FROM jobs WHERE job_id = ?", (job,)) != "leased"
            or db_value(db, "SELECT worker FROM jobs WHERE job_id = ?", (job,)) != "victim"
        ),
        15,
        "the killed worker's job to be re-issued",
    )
    rescuers = [
        start_worker(lab, host, tmp_path, f"rescuer{i}", "--slots", "2", "--exit-when-done")
        for i, host in enumerate((w2, w3), start=2)
    ]
    assert coordinator.wait(timeout=90) == 0, logs(tmp_path)
    assert all(r.wait(timeout=30) == 0 for r in rescuers), logs(tmp_path)
    assert db_value(db, "SELECT attempt FROM jobs WHERE job_id = ?", (job,)) >= 2
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE job_id = ?", (job,)) == 1
    assert str(db_value(db, "SELECT worker FROM ledger WHERE job_id = ?", (job,))).startswith(
        "rescuer"
    )
    assert association(db) == EXPECTED
    result = close_books(tmp_path)
    record_scenario(tmp_path, "SIGKILL a worker mid-game", 1, result)


def test_cut_link_longer_than_the_lease_then_restored(lab, tmp_path: Path) -> None:
    campaign = lab_campaign(tmp_path, lab, duration_s=1.0, job_lease_s=4.0)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path, "--serve")
    w1, w2, w3 = lab.workers
    victim = start_worker(lab, w1, tmp_path, "victim", "--slots", "1", "--exit-when-done")
    wait_for(lambda: leased_to(db, "victim") is not None, 30, "a job leased to victim")
    job = leased_to(db, "victim")
    lab.cut(w1)
    cut_at = time.monotonic()
    rescuers = [
        start_worker(lab, host, tmp_path, f"rescuer{i}", "--slots", "2", "--exit-when-done")
        for i, host in enumerate((w2, w3), start=2)
    ]
    try:
        wait_for(
            lambda: db_value(db, "SELECT worker FROM jobs WHERE job_id = ?", (job,)) != "victim",
            20,
            "the cut-off worker's job to be re-issued",
        )
        wait_for(
            lambda: spooled_results([tmp_path / "spool-victim.db"]) == 1,
            10,
            "the cut-off worker to spool its result",
        )
        cut_for = 1.5 * LEASE_MS / 1000  # both ends have given the link up by then
        wait_for(lambda: time.monotonic() - cut_at > cut_for, 10, "the cut to outlast the lease")
    finally:
        lab.restore(w1)
    cut_s = time.monotonic() - cut_at
    coordinator_log = tmp_path / "coordinator.log"
    wait_for(
        lambda: coordinator_log.read_text().count("worker victim is up") >= 2,
        20,
        "the worker to reconnect",
    )
    wait_for(
        lambda: spooled_results([tmp_path / "spool-victim.db"]) == 0,
        30,
        "the spooled result to be answered",
    )
    wait_for(lambda: len(association(db)) == 2, 90, "the campaign's end")
    assert all(r.wait(timeout=30) == 0 for r in rescuers), logs(tmp_path)
    assert victim.wait(timeout=30) == 0, logs(tmp_path)
    assert stop(coordinator) == 0  # the campaign had ended
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE job_id = ?", (job,)) == 1
    assert db_value(db, "SELECT attempt FROM jobs WHERE job_id = ?", (job,)) >= 2
    refused = db_value(
        db, "SELECT COUNT(*) FROM rejections WHERE reason LIKE ?", (f"job {job} attempt 1:%",)
    )
    assert refused == 1, "the stale result should be refused exactly once"
    assert association(db) == EXPECTED
    result = close_books(tmp_path)
    record_scenario(
        tmp_path, "cut a worker's link past the lease, restore it", 1, result, cut_s=round(cut_s, 1)
    )


def test_coordinator_sigkilled_and_restarted_resumes_from_its_database(lab, tmp_path: Path) -> None:
    campaign = lab_campaign(tmp_path, lab, duration_s=0.2, rates=CLOSE_RATES)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path)
    workers = [
        start_worker(lab, host, tmp_path, f"w{i}", "--slots", "2", "--exit-when-done")
        for i, host in enumerate(lab.workers, start=1)
    ]
    wait_for(lambda: (db_value(db, "SELECT COUNT(*) FROM ledger") or 0) >= 6, 60, "six games")
    os.killpg(coordinator.pid, signal.SIGKILL)
    coordinator.wait()
    folded_before = db_value(db, "SELECT COUNT(*) FROM ledger")
    coordinator = start_coordinator(lab, campaign, tmp_path)
    assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
    assert all(w.wait(timeout=30) == 0 for w in workers), logs(tmp_path)
    assert db_value(db, "SELECT COUNT(*) FROM ledger") > folded_before
    assert set(association(db)) == {"A", "B"}
    result = close_books(tmp_path)
    assert result.folded == db_value(db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'")
    record_scenario(
        tmp_path,
        "SIGKILL the coordinator, restart it",
        1,
        result,
        planned=2,
        folded_before_kill=folded_before,
    )


def test_a_pairing_whose_games_always_fail_ends_the_campaign_blocked(lab, tmp_path: Path) -> None:
    """b1's team crashes in every game: after retry_limit attempts each of its pairings is
    settled, cluster B ends 'blocked' and the campaign ends, on real hosts."""
    campaign = lab_campaign(tmp_path, lab, duration_s=0.2)
    body = yaml.safe_load(campaign.read_text())
    for opponent in body["opponents"]:
        if opponent["name"] == "b1":
            opponent["fail_rate"] = 1.0
    campaign.write_text(yaml.safe_dump(body, sort_keys=False))
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path)
    workers = [
        start_worker(lab, host, tmp_path, f"w{i}", "--slots", "2", "--exit-when-done")
        for i, host in enumerate(lab.workers, start=1)
    ]
    assert coordinator.wait(timeout=120) == 0, logs(tmp_path)
    assert all(w.wait(timeout=30) == 0 for w in workers), logs(tmp_path)
    reasons = {row[0]: row[1] for row in rows_of(db, "SELECT cluster, reason FROM association")}
    assert reasons == {"A": "decided", "B": "blocked"}
    failed = db_value(db, "SELECT SUM(failures) FROM jobs WHERE opponent = 'b1'")
    result = close_books(tmp_path)
    record_scenario(
        tmp_path, "a pairing whose games always fail", failed, result, ended="yes (B blocked)"
    )


def rows_of(db: Path, sql: str) -> list[tuple]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
        return conn.execute(sql).fetchall()


def test_hostile_messages_leave_the_table_as_an_undisturbed_run(lab, tmp_path: Path) -> None:
    tables = {}
    sent: dict[str, int] = {}
    for run in ("undisturbed", "hostile"):
        tmp = tmp_path / run
        tmp.mkdir()
        # Equal formations, a strict HDI and a budget: the campaign lasts a known number of
        # games, whatever the seeds: 48 one-second games a cluster on 6 slots, about 30 s,
        # twice what the attack takes (15-19 s measured), so it cannot end first.
        campaign = lab_campaign(
            tmp,
            lab,
            duration_s=1.0,
            job_lease_s=3.0,
            rates=EQUAL_RATES,
            decision={"mass": 0.999, "max_games": 48},
        )
        coordinator = start_coordinator(lab, campaign, tmp)
        workers = [
            start_worker(lab, host, tmp, f"w{i}", "--slots", "2", "--exit-when-done")
            for i, host in enumerate(lab.workers, start=1)
        ]
        if run == "hostile":
            attacker = lab.workers[0].popen(
                [
                    sys.executable,
                    str(Path(__file__).with_name("hostile.py")),
                    "--connect",
                    f"tcp/{lab.coordinator.address}:{PORT}",
                    "--cfg",
                    NO_SHM,
                    "--count",
                    "10000",
                    "--out",
                    str(tmp / "sent.json"),
                ],
                log=tmp / "attacker.out",
            )
            assert attacker.wait(timeout=90) == 0, (tmp / "attacker.out").read_text()
            assert coordinator.poll() is None, "the campaign ended before the attack did"
            sent = json.loads((tmp / "sent.json").read_text())
        assert coordinator.wait(timeout=120) == 0, logs(tmp)
        assert all(w.wait(timeout=30) == 0 for w in workers), logs(tmp)
        tables[run] = table_rows(tmp / "farm.db")
        result = close_books(tmp)
    assert tables["hostile"] == tables["undisturbed"]
    assert sent["total"] == 10000
    assert result.rejected >= sent["counted"], (result, sent)
    record_scenario(
        tmp_path / "hostile",
        "10,000 hostile messages",
        sent["total"],
        result,
        range_attacks=sent["range_attacks"],
        attack_s=sent["seconds"],
        refused_in_reply=sent["counted"],
        kinds=sent["kinds"],
    )


def table_rows(db: Path) -> list[tuple]:
    store = Store.read_only(db)
    try:
        return [
            (r.cluster, r.formation, round(r.mean, 9), r.games, r.reason)
            for r in store.association()
        ]
    finally:
        store.close()


LOAD_WORKERS = 64
LOAD_S = 20.0
DRAIN_S = 60.0


def _drained(workers: list[subprocess.Popen[bytes]], tmp: Path, within: float) -> list[int]:
    """The exit codes of SIGTERMed load workers, or a failure naming those still up
    `within` seconds later with the end of each one's log and the coordinator's."""
    deadline = time.monotonic() + within
    for w in workers:
        with contextlib.suppress(subprocess.TimeoutExpired):
            w.wait(timeout=max(0.0, deadline - time.monotonic()))
    stuck = [f"load{i:02d}" for i, w in enumerate(workers) if w.poll() is None]
    if stuck:
        tails = "\n".join(
            f"--- {name}\n" + "\n".join((tmp / f"{name}.log").read_text().splitlines()[-15:])
            for name in [*stuck[:4], "coordinator"]
        )
        for w in workers:
            if w.poll() is None:
                os.killpg(w.pid, signal.SIGKILL)
        pytest.fail(
            f"{len(stuck)} workers still draining {within:.0f} s after SIGTERM: {stuck}\n{tails}"
        )
    return [int(w.returncode) for w in workers]


def test_load_64_workers_nothing_lost_nothing_doubled(lab, tmp_path: Path) -> None:
    rates = {"a1": {"F1": 0.3, "F2": 0.3}, "b1": {"F1": 0.3, "F2": 0.3}}
    # Equal formations, a 99.9% HDI and a tiny ROPE: hardly ever a verdict within the
    # load, although the formations are compared after every game (--serve keeps the
    # coordinator up should one come).
    decision = {
        "allocation": "top-two",
        "mass": 0.999,
        "rope": [-0.0005, 0.0005],
        "max_games": 1_000_000,
    }
    campaign = lab_campaign(tmp_path, lab, duration_s=0.0, rates=rates, decision=decision)
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path, "--serve")
    hosts = lab.workers
    workers = [
        start_worker(lab, hosts[i % len(hosts)], tmp_path, f"load{i:02d}", "--slots", "1")
        for i in range(LOAD_WORKERS)
    ]
    spawned = time.monotonic()
    wait_for(
        lambda: (db_value(db, "SELECT COUNT(DISTINCT worker) FROM ledger") or 0) == LOAD_WORKERS,
        120,
        "every worker to fold a game",
    )
    started = time.monotonic()
    folded_at_start = db_value(db, "SELECT COUNT(*) FROM ledger")
    # The load itself: every worker busy for LOAD_S (unless the coordinator dies), then
    # all drain at once.
    with contextlib.suppress(subprocess.TimeoutExpired):
        coordinator.wait(timeout=LOAD_S)
    assert coordinator.poll() is None, logs(tmp_path)
    for w in workers:
        os.killpg(w.pid, signal.SIGTERM)
    codes = _drained(workers, tmp_path, DRAIN_S)  # about 3.5 s when all goes well
    assert codes == [0] * LOAD_WORKERS, logs(tmp_path)
    elapsed = time.monotonic() - started
    folded_under_load = db_value(db, "SELECT COUNT(*) FROM ledger") - folded_at_start
    assert coordinator.poll() is None, "the coordinator should still be running"
    assert stop(coordinator) == INTERRUPTED
    assert db_value(db, "SELECT COUNT(*) FROM jobs WHERE state = 'leased'") == 0
    result = close_books(tmp_path)
    if result.reissues == 0:
        assert result.played == result.folded, result
    record_scenario(
        tmp_path,
        f"load: {LOAD_WORKERS} workers, zero-length games",
        0,
        result,
        ended="stopped after the load",
        startup_s=round(started - spawned, 1),
        load_s=round(elapsed, 1),
        games_per_s=round(folded_under_load / elapsed, 1),
    )


RCSS_PARAMS, RCSS_WHY = rcsskit.find_rcss()


@pytest.mark.rcss
@pytest.mark.skipif(RCSS_PARAMS is None, reason=RCSS_WHY)
def test_real_games_on_two_hosts_one_worker_sigkilled_and_restarted(lab, tmp_path: Path) -> None:
    """Real games (rcssserver, helios-base) on two worker hosts; one worker is SIGKILLed in
    the middle of a game and started again; every game is counted once."""
    bus = {
        "listen": [f"tcp/{lab.coordinator.address}:{PORT}"],
        "lease_ms": LEASE_MS,
        "job_lease_s": 60.0,
        "zenoh": {"transport/shared_memory/enabled": False},
    }
    params = {**RCSS_PARAMS, "time_limit_s": 120}  # type: ignore[dict-item]
    campaign = rcsskit.campaign_file(
        tmp_path, params, bus, name="rcss-lab", corners=6, block_games=2, max_games=4, seed=11
    )
    db = tmp_path / "farm.db"
    coordinator = start_coordinator(lab, campaign, tmp_path)
    w1, w2, _ = lab.workers
    rcss = ("--backend", "rcss", "--slots", "1")
    victim = start_worker(lab, w1, tmp_path, "victim", *rcss)
    other = start_worker(lab, w2, tmp_path, "other", *rcss, "--exit-when-done")
    wait_for(lambda: leased_to(db, "victim") is not None, 60, "a real game on the victim")
    time.sleep(3.0)  # the game under way
    job = leased_to(db, "victim")
    os.killpg(victim.pid, signal.SIGKILL)
    victim.wait()
    again = start_worker(lab, w1, tmp_path, "victim", *rcss, "--exit-when-done")
    assert coordinator.wait(timeout=300) == 0, logs(tmp_path)
    assert other.wait(timeout=60) == 0 and again.wait(timeout=60) == 0, logs(tmp_path)
    assert db_value(db, "SELECT COUNT(*) FROM ledger WHERE job_id = ?", (job,)) == 1
    assert db_value(db, "SELECT attempt FROM ledger WHERE job_id = ?", (job,)) >= 2
    assert rcsskit.processes_in(tmp_path) == []
    result = close_books(tmp_path)
    record_scenario(
        tmp_path, "real games (rcssserver): SIGKILL a worker mid-game, restart it", 1, result
    )
