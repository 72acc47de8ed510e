"""The odd-worker check on synthetic games: how soon a biased worker is flagged, how often
an honest one is.

Four workers take turns playing a farm's games (round robin, as equal workers do) over
the pairings of three clusters with rates measured in real campaigns, 37 corner kicks
a game; the coordinator's check (`common/stats/odd_workers.flagged`, the function the
engine and `table` call) runs after every round of four games. Two scenarios:

1. one worker plays every game with its pairing's rate shifted by +0.10 (on every
   pairing; then on one pairing only, man-marking's F1 at 0.235): the games it had
   played on the pairing it is flagged on when it is first flagged, the farm's games
   until then, and whether an honest worker was flagged first;
2. every worker honest: false alarms, as workers flagged per 1,000 worker-pairings
   after a long campaign, and the share of campaigns with any flag (the theorem's
   family-wise error, at most alpha = 0.01 with at most 16 workers).

Each at dispersion 1.0 (independent kicks, the theorem's condition) and 1.3 (each
game's rate drawn from a Beta so that a game's successes vary 1.3 times the binomial
variance, as real games do; see docs/measured.md).

    python benchmarks/bench_odd_workers.py [--runs 200] [--games 2400] [--seed 1]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from cornerfarm.common.stats.draws import game_successes
from cornerfarm.common.stats.odd_workers import Pairing, flagged

KICKS = 37
WORKERS = 4
ALPHA = 0.01
EXPECTED_WORKERS = 16
RATES = {  # (cluster, opponent) -> rates of F1-F3: the real-rate clusters of bench_decision
    ("zonal", "ZoneA"): (0.048, 0.005, 0.086),
    ("man-marking", "ManA"): (0.235, 0.011, 0.095),
    ("high-line", "HighA"): (0.444, 0.027, 0.319),
}
PAIRINGS = [
    (Pairing(cluster, f"F{i + 1}", opponent), rate)
    for (cluster, opponent), rates in RATES.items()
    for i, rate in enumerate(rates)
]


ONE_PAIRING = PAIRINGS[3][0]
"""man-marking, F1 (0.235): the scenario where one pairing only is played otherwise."""


def campaign(
    rng: np.random.Generator,
    games: int,
    shift: float,
    dispersion: float,
    only: Pairing | None = None,
) -> tuple[int | None, int | None, set[tuple[str, Pairing]]]:
    """One run: (the bad worker's games on its pairing at its first flag, the farm's
    games by then, the honest worker-pairings flagged by the end (or by the first flag
    of the bad worker, when there is one))."""
    played: dict[Pairing, list[tuple[str | None, int, int]]] = {p: [] for p, _ in PAIRINGS}
    honest_flags: set[tuple[str, Pairing]] = set()
    for g in range(games):
        pairing, rate = PAIRINGS[g % len(PAIRINGS)]
        worker = f"w{(g // len(PAIRINGS)) % WORKERS}"
        bad = shift != 0.0 and worker == "w0" and only in (None, pairing)
        played[pairing].append(
            (worker, KICKS, game_successes(rng, KICKS, rate + (shift if bad else 0.0), dispersion))
        )
        if (g + 1) % WORKERS:
            continue
        for flag in flagged({pairing: played[pairing]}, ALPHA, EXPECTED_WORKERS, len(PAIRINGS)):
            if flag.worker == "w0" and shift != 0.0:
                mine = sum(1 for w, _, _ in played[flag.pairing] if w == "w0")
                return mine, g + 1, honest_flags
            honest_flags.add((flag.worker, flag.pairing))
    return None, None, honest_flags


def wilson(hits: int, runs: int, z: float = 1.96) -> tuple[float, float]:
    if runs == 0:
        return 0.0, 1.0
    p = hits / runs
    centre = (p + z * z / (2 * runs)) / (1 + z * z / runs)
    half = z * math.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs)) / (1 + z * z / runs)
    return max(0.0, centre - half), min(1.0, centre + half)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--games", type=int, default=2400, help="games of each campaign")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print(
        f"{WORKERS} workers, {len(PAIRINGS)} pairings, {KICKS} kicks a game, alpha {ALPHA}, "
        f"{args.runs} runs of {args.games} games each\n"
    )
    print("1. one worker's rate shifted by +0.10")
    print("dispersion  shifted on    flagged  its games on the pairing (median, 90%)  "
          "farm games (median)  honest flagged first")  # fmt: skip
    for dispersion, only in ((1.0, None), (1.3, None), (1.0, ONE_PAIRING), (1.3, ONE_PAIRING)):
        started = time.monotonic()
        found, farm, early = [], [], 0
        for _ in range(args.runs):
            mine, total, honest = campaign(rng, args.games, 0.10, dispersion, only)
            if mine is not None and total is not None:
                found.append(mine)
                farm.append(total)
            early += bool(honest)
        share = len(found) / args.runs
        mid = np.median(found) if found else float("nan")
        p90 = np.percentile(found, 90) if found else float("nan")
        where = "every pairing" if only is None else str(only)
        print(
            f"{dispersion:<10}  {where:<20}  {share:>7.1%}  {mid:>6.0f}, {p90:>4.0f}"
            f"{'':>31}{np.median(farm) if farm else float('nan'):>6.0f}"
            f"  {early}/{args.runs}  ({time.monotonic() - started:.0f} s)"
        )
    print("\n2. every worker honest")
    print("dispersion  flags per 1,000 worker-pairings  campaigns with a flag (95% interval)")
    for dispersion in (1.0, 1.3):
        flags, runs_with = 0, 0
        for _ in range(args.runs):
            _, _, honest = campaign(rng, args.games, 0.0, dispersion)
            flags += len(honest)
            runs_with += bool(honest)
        per_thousand = 1000 * flags / (args.runs * WORKERS * len(PAIRINGS))
        lo, hi = wilson(runs_with, args.runs)
        print(
            f"{dispersion:<10}  {per_thousand:>29.2f}  {runs_with / args.runs:>8.1%} "
            f"[{lo:.1%}, {hi:.1%}]"
        )


if __name__ == "__main__":
    main()
