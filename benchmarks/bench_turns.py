"""Clusters taking turns on a small farm: games until every cluster has evidence.

Drives the coordinator's engine (real SQLite store, no bus) on the paper's campaign
(examples/paper.yaml: three clusters, three formations, blocks of 10 games) with a farm
of `--slots` slots that folds one game per slot per round. Prints, for each cluster, the
games the farm had played when that cluster's first game came back and when it was
decided, and the games to the last decision, averaged over `--seeds` campaign seeds
(the games' outcomes follow the seeds). Counts of games, not seconds: the same for the
same campaign whatever the machine.

    python benchmarks/bench_turns.py [--slots 2] [--seeds 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from cornerfarm.common import messages as m
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.store import Store


def play(job: m.Job) -> m.Result:
    n = job.corner_kicks
    k = int(np.random.default_rng(job.seed).binomial(n, job.params["true_rate"]))
    return m.result_of(
        job, ok=True, n=n, k=k, outcomes={"goal": k, "captured": n - k}, worker="bench"
    )


def one_campaign(seed: int, slots: int, tmp: Path) -> tuple[dict[str, int], dict[str, int]]:
    """Games played when each cluster's first game came back, and when it was decided."""
    campaign = load_campaign(example_path())
    campaign = dataclasses.replace(campaign, seed=seed, store_path=tmp / f"turns-{seed}.db")
    store = Store.create_or_resume(campaign.store_path, campaign)
    engine = Engine(campaign, store)
    first: dict[str, int] = {}
    decided: dict[str, int] = {}
    played = 0
    now = 1.0
    with store.transaction():
        engine.replan_all(now)
    while not engine.finished and played < 100_000:
        now += 1.0
        with store.transaction():
            jobs = engine.lease_jobs("bench", slots, [campaign.backend], now)
            for job in jobs:
                engine.accept_result(play(job), now)
                played += 1
                first.setdefault(job.cluster, played)
            engine.replan_dirty(now + 1.0)
            for cluster in engine.associations:
                decided.setdefault(cluster, played)
        if not jobs:
            with store.transaction():
                engine.replan_all(now)
    store.close()
    return first, decided


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    firsts, lasts = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            first, decided = one_campaign(seed, args.slots, Path(tmp))
            firsts.append(max(first.values()))
            lasts.append(max(decided.values()))
    print(f"paper campaign, {args.slots} slots, {args.seeds} campaign seeds: games played until")
    print(
        f"  every cluster had its first game back: mean {np.mean(firsts):.1f} "
        f"(range {min(firsts)}-{max(firsts)})"
    )
    print(
        f"  the last cluster was decided:          mean {np.mean(lasts):.1f} "
        f"(range {min(lasts)}-{max(lasts)})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
