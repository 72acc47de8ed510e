"""Farm throughput, side by side with raw Zenoh, and campaign wall time against its ideal.

Part 1 (for 1, 4, 16, 64 client processes), measured in one run:
- raw: Zenoh query round trips per second of N client processes (a loop of `get`)
  against a router whose queryable answers at once;
- coordinator: results folded per second when N client processes speak the worker
  protocol in the same kind of loop, with no games: each job request carries the
  results of the jobs the previous answer leased (as many as a worker asks for when
  its games are short: one slot plus its full prefetch). Ratio = folded/s / raw
  round trips/s: what the coordinator sustains (goal: >= 0.5). The same with one
  result per round trip (no prefetch) is shown beside it;
- farm: N real worker processes, each with a game-slot process, zero-length synthetic
  games: end to end, on one machine, so workers, slots and coordinator share its
  cores; and the dispatch latency a worker sees (a probe's job request under load).

Part 2: a campaign of real-length games (sleeping synthetic games) to its budget;
ratio = wall time / (total game time / slots) (goal: <= 1.02).

Run: python benchmarks/bench_farm.py [--seconds 8] [--workers 1,4,16,64]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import signal
import socket
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml
import zenoh

from cornerfarm.cli.local_farm import cornerfarm_command, free_port, worker_args
from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.store import Store
from cornerfarm.worker.pace import MAX_PREFETCH_PER_SLOT


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_listening(port: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not listening(port):
        if time.monotonic() > deadline:
            raise RuntimeError(f"nothing listens on {port}")
        time.sleep(0.05)


# -- raw Zenoh ------------------------------------------------------------------------
def raw_router(port: int, ready: Any, stop: Any) -> None:
    bus = BusConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",))
    with open_session(bus) as session:
        body = m.encode(m.Ack("j0000000", 1, "folded"))

        def answer(query: zenoh.Query) -> None:
            query.reply("bench/raw", body)
            query.drop()

        queryable = session.declare_queryable("bench/raw", answer)
        ready.set()
        stop.wait()
        queryable.undeclare()


def raw_client(port: int, seconds: float, counts: Any) -> None:
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    payload = m.encode(m.Result("j0000000", 1, "c", "A", "F1", "a", True, 37, 5, {"goal": 5}, "w"))
    with open_session(bus) as session:
        done = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for _ in session.get("bench/raw", payload=payload, timeout=5):
                pass
            done += 1
    counts.put(done)


def raw_rate(clients: int, seconds: float) -> float:
    ctx = mp.get_context("spawn")  # never fork a process that runs Zenoh's threads
    port = free_port()
    ready, stop = ctx.Event(), ctx.Event()
    router = ctx.Process(target=raw_router, args=(port, ready, stop))
    router.start()
    ready.wait(20)
    counts = ctx.Queue()
    procs = [ctx.Process(target=raw_client, args=(port, seconds, counts)) for _ in range(clients)]
    for p in procs:
        p.start()
    total = sum(counts.get(timeout=seconds + 60) for _ in procs)
    for p in procs:
        p.join()
    stop.set()
    router.join(10)
    return total / seconds


# -- the coordinator alone, driven by protocol clients --------------------------------
def protocol_client(port: int, name: str, batch: int, seconds: float, counts: Any) -> None:
    """A worker without games: each request returns the results of the last answer's jobs."""
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    keys = Keys()
    with open_session(bus) as session:
        held: list[m.Job] = []
        rounds = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            results = [
                m.to_dict(
                    m.result_of(
                        j, ok=True, n=37, k=11, outcomes={"goal": 11, "captured": 26}, worker=name
                    )
                )
                for j in held
            ]
            request = m.JobRequest(name, batch, ["synthetic"], results=results, hold=False)
            held = []
            for reply in session.get(keys.jobs(name), payload=m.encode(request), timeout=10):
                if reply.ok is not None:
                    answer = m.decode(reply.ok.payload.to_bytes(), m.JobBatch)
                    held = [m.job_from_dict(j) for j in answer.jobs]
            rounds += 1
    counts.put(rounds)


def coordinator_rate(clients: int, batch: int, seconds: float) -> tuple[float, float]:
    """Folded/s and coordinator CPU ms per fold with `clients` protocol clients."""
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        port = free_port()
        coordinator = cornerfarm("coordinator", str(campaign_file(directory, port, 0.0, 10**7)))
        try:
            wait_listening(port)
            counts = ctx.Queue()
            procs = [
                ctx.Process(
                    target=protocol_client, args=(port, f"p{i}", batch, seconds + 3, counts)
                )
                for i in range(clients)
            ]
            for p in procs:
                p.start()
            time.sleep(3.0)  # the clients are connected and folding
            db = directory / "bench.db"
            start_count, t0, cpu0 = folded(db), time.monotonic(), cpu_seconds(coordinator.pid)
            time.sleep(seconds)
            count = folded(db) - start_count
            rate = count / (time.monotonic() - t0)
            cpu_per_fold = (cpu_seconds(coordinator.pid) - cpu0) / max(count, 1)
            for _ in procs:
                counts.get(timeout=60)
            for p in procs:
                p.join()
        finally:
            stop_all([coordinator])
        return rate, 1000 * cpu_per_fold


# -- the farm ---------------------------------------------------------------------------
def campaign_file(directory: Path, port: int, duration: float, max_games: int) -> Path:
    body = {
        "campaign": "bench",
        "seed": 1,
        "formations": [{"name": "F1"}, {"name": "F2"}],
        "backend": {"name": "synthetic", "params": {"duration_s": duration}},
        "decision": {"rule": "glr", "allocation": "top-two", "max_games": max_games},
        "bus": {"listen": [f"tcp/127.0.0.1:{port}"]},
        "store": {"path": str(directory / "bench.db")},
        "opponents": [{"name": "a", "cluster": "A", "true_rates": {"F1": 0.3, "F2": 0.3}}],
    }
    path = directory / "bench.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def cornerfarm(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        cornerfarm_command(*args),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def worker(port: int, directory: Path, name: str, *extra: str) -> subprocess.Popen[bytes]:
    """A single-slot worker process with its spool and game directory in `directory`."""
    return cornerfarm(*worker_args(f"tcp/127.0.0.1:{port}", name, directory, *extra))


def stop_all(processes: list[subprocess.Popen[bytes]]) -> None:
    for p in processes:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    for p in processes:
        p.wait()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of one process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def folded(db: Path) -> int:
    store = Store.read_only(db)
    try:
        return int(store.conn.execute("SELECT COUNT(*) FROM ledger").fetchone()[0])
    finally:
        store.close()


def probe_latency(port: int, samples: int = 30) -> float:
    """Median round trip of a job request (slots=0: nothing is leased, the farm is not
    disturbed) while the farm is under load, in milliseconds."""
    bus = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    keys = Keys()
    times = []
    with open_session(bus) as session:
        request = m.encode(m.JobRequest("probe", 0, ["synthetic"]))
        for _ in range(samples):
            t0 = time.perf_counter()
            for _ in session.get(keys.jobs("probe"), payload=request, timeout=10):
                pass
            times.append(1000 * (time.perf_counter() - t0))
    return statistics.median(times)


def farm_rate(workers: int, seconds: float) -> tuple[float, float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        port = free_port()
        campaign = campaign_file(directory, port, 0.0, 10_000_000)
        coordinator = cornerfarm("coordinator", str(campaign))
        wait_listening(port)
        procs = [coordinator] + [worker(port, directory, f"b{i}") for i in range(workers)]
        try:
            db = directory / "bench.db"
            warm_end = time.monotonic() + 60
            while folded(db) < 5 * workers and time.monotonic() < warm_end:
                time.sleep(0.2)
            start_count, t0 = folded(db), time.monotonic()
            cpu0 = cpu_seconds(coordinator.pid)
            latency = probe_latency(port)
            time.sleep(max(0.0, seconds - (time.monotonic() - t0)))
            count = folded(db) - start_count
            rate = count / (time.monotonic() - t0)
            cpu_per_fold = (cpu_seconds(coordinator.pid) - cpu0) / max(count, 1)
        finally:
            stop_all(procs)
        return rate, latency, cpu_per_fold


def campaign_wall(slots: int, duration: float, games: int) -> tuple[float, float, float]:
    """Workers start first and join the router within 50 ms of its start, so the
    campaign's wall time is not their staggered start-up."""
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        port = free_port()
        campaign = campaign_file(directory, port, duration, games)
        fast_join = [
            "--cfg",
            "connect/timeout_ms:-1",
            "--cfg",
            'connect/retry:{"period_init_ms": 50, "period_max_ms": 50}',
        ]
        procs = [
            worker(port, directory, f"c{i}", "--exit-when-done", *fast_join) for i in range(slots)
        ]
        time.sleep(3.0)  # every worker process is up and waiting for the router
        coordinator = cornerfarm("coordinator", str(campaign))
        procs.append(coordinator)
        try:
            coordinator.wait(timeout=games * duration * 4 + 120)
            store = Store.read_only(directory / "bench.db")
            first_fold, last_fold = store.conn.execute(
                "SELECT MIN(folded_at), MAX(folded_at) FROM ledger"
            ).fetchone()
            count = store.conn.execute("SELECT COUNT(*) FROM ledger").fetchone()[0]
            busiest = store.conn.execute(
                "SELECT MAX(c) FROM (SELECT COUNT(*) c FROM ledger GROUP BY worker)"
            ).fetchone()[0]
            store.close()
        finally:
            stop_all(procs)
        ideal = count * duration / slots
        # From the start of the first game (its fold less one game) to the last fold.
        return last_fold - (first_fold - duration), ideal, busiest * duration


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--workers", default="1,4,16,64")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    batch = 1 + MAX_PREFETCH_PER_SLOT
    print(
        f"coordinator: folded/s with protocol clients, {batch} results per round trip (and 1);\n"
        "farm: real workers and game slots, end to end on this machine's cores.\n"
        "ratio = folded/s / raw round trips/s with as many clients (goal: coordinator >= 0.5)."
    )
    print(
        f"{'clients':>7} {'raw rt/s':>9} | {'coordinator':>11} {'ratio':>6} {'ms/fold':>8}"
        f" {'(1/rt)':>7} {'ratio':>6} | {'farm':>6} {'ratio':>6} {'dispatch ms':>11}"
        f" {'ms/fold':>8}",
        flush=True,
    )
    for n in (int(x) for x in args.workers.split(",")):
        raw = raw_rate(n, args.seconds)
        alone, alone_cpu = coordinator_rate(n, batch, args.seconds)
        single, _ = coordinator_rate(n, 1, args.seconds)
        rate, latency, cpu_per_fold = farm_rate(n, args.seconds)
        if min(alone, single, rate) <= 0:
            raise SystemExit(f"bench_farm: nothing was folded with {n} clients: a broken run")
        rows.append(
            {
                "clients": n,
                "raw_round_trips_per_s": raw,
                "coordinator_folded_per_s": alone,
                "coordinator_ratio": alone / raw,
                "coordinator_cpu_ms_per_fold": alone_cpu,
                "coordinator_results_per_round_trip": batch,
                "coordinator_folded_per_s_one_per_round_trip": single,
                "farm_folded_per_s": rate,
                "farm_ratio": rate / raw,
                "dispatch_latency_ms": latency,
                "farm_coordinator_cpu_ms_per_fold": 1000 * cpu_per_fold,
            }
        )
        print(
            f"{n:>7} {raw:>9.0f} | {alone:>11.0f} {alone / raw:>6.2f} {alone_cpu:>8.3f}"
            f" {single:>7.0f} {single / raw:>6.2f} | {rate:>6.0f} {rate / raw:>6.2f}"
            f" {latency:>11.2f} {1000 * cpu_per_fold:>8.3f}",
            flush=True,
        )
    slots, duration, games = 8, 1.0, 160
    wall, ideal, busiest = campaign_wall(slots=slots, duration=duration, games=games)
    print(
        f"\ncampaign of {games} games of {duration:g} s on {slots} single-slot workers: "
        f"wall {wall:.2f} s; ideal (game time / slots) {ideal:.2f} s, ratio {wall / ideal:.3f}; "
        f"busiest worker's game time {busiest:.2f} s, ratio {wall / busiest:.3f}"
    )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "throughput": rows,
                    "campaign": {"wall_s": wall, "ideal_s": ideal, "busiest_s": busiest},
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
