"""What stopping the games nobody needs saves: a farm whose workers obey StopGames against
one whose workers play every leased game to its end, side by side on the same seeds.

The farm is simulated around the coordinator's own Engine (a real SQLite store, the
planner, leases, folds, `games_to_stop`): S slots, games of one time unit each (drawn
in 0.8-1.2), synthetic outcomes at the success rates measured in real rcssserver
campaigns (zonal, man-marking, high-line; three formations each), `rule: odds,
allocation: balanced`. Both arms cancel a retired formation's queued games (the engine
does); they differ only in what a worker does with a leased game nobody needs. Printed:
the game time spent until the campaign ends (a stopped game costs what it played), in
games; the games the coordinator named to stop; the game time the playing arm spent on
them after they were named (what stopping saves; the simulated stop is immediate, a
real one comes within a second), in games and as a share of the whole; the time to the
end. The two arms' totals differ also by chance (their games differ once one stops),
so the saving is measured on the named games themselves.

    python benchmarks/bench_stops.py [--slots 2,8,32] [--runs 20]
"""

from __future__ import annotations

import argparse
import heapq
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cornerfarm.common import messages as m
from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.store import Store

RATES = {
    "zonal": {"F1": 0.048, "F2": 0.005, "F3": 0.086},
    "man-marking": {"F1": 0.235, "F2": 0.011, "F3": 0.095},
    "high-line": {"F1": 0.444, "F2": 0.027, "F3": 0.319},
}
"""Goal or shot on target per corner kick, from real rcssserver campaigns with helios-base teams."""


def campaign_file(directory: Path, seed: int) -> Path:
    body = {
        "campaign": "stops",
        "seed": seed,
        "formations": [{"name": f} for f in ("F1", "F2", "F3")],
        "backend": {"name": "synthetic"},
        "games": {"corner_kicks": 37},
        "decision": {"rule": "odds", "allocation": "balanced", "max_games": 600},
        "store": {"path": str(directory / "farm.db")},
        "opponents": [
            {"name": f"{cluster}-{i}", "cluster": cluster, "true_rates": rates}
            for cluster, rates in RATES.items()
            for i in (1, 2)
        ],
    }
    path = directory / "campaign.yaml"
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


def play_farm(slots: int, seed: int, obey: bool) -> tuple[float, float, int, float]:
    """(game time spent, time to the end, games named to stop, game time played on them
    after they were named) of one campaign on `slots` simulated slots."""
    rng = np.random.default_rng([seed, slots])
    with tempfile.TemporaryDirectory(prefix="bench-stops-") as tmp:
        campaign = load_campaign(campaign_file(Path(tmp), seed))
        store = Store.create_or_resume(Path(tmp) / "farm.db", campaign)
        engine = Engine(campaign, store)
        with store.transaction():
            engine.replan_all(0.0)
        running: list[tuple[float, float, str, m.Job]] = []  # (end, start, id, job)
        now, spent, after = 0.0, 0.0, 0.0
        named: dict[tuple[str, int], float] = {}  # game -> when it was first named
        while not engine.finished:
            with store.transaction():
                for job in engine.lease_jobs("w", slots - len(running), ["synthetic"], now):
                    heapq.heappush(running, (now + rng.uniform(0.8, 1.2), now, job.job_id, job))
            if not running:
                raise SystemExit(f"seed {seed}: nothing to play and the campaign not finished")
            end, start, _, job = heapq.heappop(running)
            now, spent = end, spent + (end - start)
            if (job.job_id, job.attempt) in named:
                after += end - named[(job.job_id, job.attempt)]
            n = job.corner_kicks
            k = int(np.random.default_rng(job.seed).binomial(n, job.params["true_rate"]))
            result = m.result_of(
                job, ok=True, n=n, k=k, outcomes={"goal": k, "captured": n - k}, worker="w"
            )
            with store.transaction():
                engine.accept_result(result, now)
                engine.replan_dirty(now)
                stop = set(engine.games_to_stop())
                for game in stop:
                    named.setdefault(game, now)
                if obey:
                    for item in [r for r in running if (r[3].job_id, r[3].attempt) in stop]:
                        running.remove(item)
                        spent += now - item[1]
                        stopped = m.result_of(
                            item[3], ok=False, n=0, k=0, outcomes={}, worker="w",
                            reason="stopped", stopped=True,
                        )  # fmt: skip
                        engine.accept_result(stopped, now)
                    heapq.heapify(running)
                    if stop:
                        engine.replan_all(now)
        store.close()
    return spent, now, len(named), after


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", default="2,8,32")
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    print("per campaign (3 clusters x 3 formations, odds + balanced), mean over runs:")
    header = (
        f"{'slots':>5} {'runs':>4} | {'games: to the end':>17} {'stop':>6} | {'named':>5} "
        f"{'played after named':>18} {'share':>6} | {'time: to the end':>16} {'stop':>6}"
    )
    print(header)
    for slots in (int(s) for s in args.slots.split(",")):
        keep = np.array([play_farm(slots, seed, obey=False) for seed in range(1, args.runs + 1)])
        stop = np.array([play_farm(slots, seed, obey=True) for seed in range(1, args.runs + 1)])
        share = keep[:, 3] / keep[:, 0]
        print(
            f"{slots:>5} {args.runs:>4} | {keep[:, 0].mean():>17.1f} {stop[:, 0].mean():>6.1f} | "
            f"{keep[:, 2].mean():>5.1f} {keep[:, 3].mean():>18.1f} {share.mean():>6.1%} | "
            f"{keep[:, 1].mean():>16.1f} {stop[:, 1].mean():>6.1f}   (share per run "
            f"{share.min():.1%}-{share.max():.1%})",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
