"""Farm throughput, side by side with raw Zenoh, and campaign wall time against its ideal.

Part 1 (for 1, 4, 16, 64 worker processes): results folded per second by the
coordinator with zero-length synthetic games, and the dispatch latency a worker sees
(a probe's job request round trip under that load), next to the raw Zenoh query
round-trip rate of as many client processes against a router whose queryable answers
at once. Ratio = folded/s / raw round trips/s (goal: >= 0.5).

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
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml
import zenoh

from cornerfarm.common import messages as m
from cornerfarm.common.bus import BusConfig, open_session
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.store import Store


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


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
            for _ in session.get(keys.jobs, payload=request, timeout=10):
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
        procs = [coordinator] + [
            cornerfarm(
                "worker",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--id",
                f"b{i}",
                "--spool",
                str(directory / f"s{i}.db"),
                "--workdir",
                str(directory / f"g{i}"),
            )
            for i in range(workers)
        ]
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
            cornerfarm(
                "worker",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--id",
                f"c{i}",
                "--exit-when-done",
                "--spool",
                str(directory / f"s{i}.db"),
                "--workdir",
                str(directory / f"g{i}"),
                *fast_join,
            )
            for i in range(slots)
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
    print(
        "folded/s: end to end on this machine (workers, game processes and coordinator\n"
        "share its cores); capacity: folds per CPU-second of the coordinator process."
    )
    print(
        f"{'workers':>7} {'raw rt/s':>10} {'folded/s':>10} {'ratio':>6} {'dispatch ms':>12}"
        f" {'coord ms/fold':>14} {'capacity/s':>11} {'cap ratio':>10}",
        flush=True,
    )
    for n in (int(x) for x in args.workers.split(",")):
        raw = raw_rate(n, args.seconds)
        rate, latency, cpu_per_fold = farm_rate(n, args.seconds)
        capacity = 1.0 / cpu_per_fold if cpu_per_fold > 0 else float("inf")
        rows.append(
            {
                "workers": n,
                "raw_round_trips_per_s": raw,
                "folded_per_s": rate,
                "ratio": rate / raw,
                "dispatch_latency_ms": latency,
                "coordinator_cpu_ms_per_fold": 1000 * cpu_per_fold,
                "coordinator_capacity_per_s": capacity,
                "capacity_ratio": capacity / raw,
            }
        )
        print(
            f"{n:>7} {raw:>10.0f} {rate:>10.0f} {rate / raw:>6.2f} {latency:>12.2f}"
            f" {1000 * cpu_per_fold:>14.3f} {capacity:>11.0f} {capacity / raw:>10.2f}",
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
