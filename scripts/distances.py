"""The two distances between defences side by side, on the shared real logs.

    python scripts/distances.py [RCG_DIR] [--shift 2.0] [--exact]

Reads the trainer-staged helios-base logs (F1__ZoneA, F1__ManA, F1__HighA) and writes a
derived one, HighB: the HighA log with every HighA player moved `--shift` metres away
from the goal it defends (the same shape, standing farther out, as a variant of one
defence would). Then it runs what `cornerfarm cluster` runs, with each distance, and
prints the distance matrices and the clusters at the default threshold as markdown.
With --exact it also solves every pair uncompressed (HiGHS, about a minute) and prints
the largest difference from the compressed distance.
"""

from __future__ import annotations

import argparse
import gzip
import itertools
import re
import tempfile
from pathlib import Path

import numpy as np

from cornerfarm.common.opponents.clustering import DEFAULT_THRESHOLD, cluster_teams
from cornerfarm.common.opponents.distance import Distance, w1, w1_exact
from cornerfarm.common.opponents.distributions import collect, defended_corners
from cornerfarm.common.opponents.partition import default_partition
from cornerfarm.common.opponents.positions import pooled
from cornerfarm.common.opponents.rcglog import read_log

REPO = Path(__file__).resolve().parents[1]
LOGS = ("F1__ZoneA.rcg.gz", "F1__ManA.rcg.gz", "F1__HighA.rcg.gz")
_RIGHT = re.compile(r"\(\(r (\d+)\) (\S+) (\S+) (\S+) ")


def moved(source: Path, target: Path, shift: float) -> Path:
    """HighA's log with the right team (the defenders) `shift` m farther from x = 52.5."""

    def away(match: re.Match[str]) -> str:
        unum, kind, state, x = match.groups()
        return f"((r {unum}) {kind} {state} {float(x) - shift:.4f} "

    with gzip.open(source, "rt") as src, gzip.open(target, "wt") as out:
        for line in src:
            if line.startswith("(show "):
                line = _RIGHT.sub(away, line)
            elif line.startswith("(team "):
                line = line.replace(" HighA ", " HighB ")
            out.write(line)
    return target


def exact_check(logs: list[Path], teams: list) -> None:
    """The largest |compressed - uncompressed| W1 over the teams' pairs."""
    corners: dict[str, list] = {}
    for path in logs:
        for corner in defended_corners(read_log(path)):
            corners.setdefault(corner.defender, []).append(corner)
    pooled_teams = {
        t.name: pooled([c.positions for c in corners[t.name]], [c.players for c in corners[t.name]])
        for t in teams
    }
    by_name = {t.name: t for t in teams}
    worst = 0.0
    for a, b in itertools.combinations(sorted(by_name), 2):
        pa, pb = pooled_teams[a], pooled_teams[b]
        exact = w1_exact(pa.points, pa.weights, pb.points, pb.weights)
        compressed = w1(np.asarray(by_name[a].positions), np.asarray(by_name[b].positions))
        worst = max(worst, abs(exact - compressed))
    print(f"largest |compressed - uncompressed| over the pairs: {worst:.3f} m\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rcg", nargs="?", type=Path, default=REPO.parent / "shared" / "rcg")
    parser.add_argument("--shift", type=float, default=2.0)
    parser.add_argument("--exact", action="store_true", help="check against uncompressed W1")
    args = parser.parse_args()
    logs = [args.rcg / name for name in LOGS]
    partition = default_partition()
    with tempfile.TemporaryDirectory() as tmp:
        logs.append(moved(args.rcg / "F1__HighA.rcg.gz", Path(tmp) / "HighB.rcg.gz", args.shift))
        teams = [t for t in collect(logs, partition).teams if t.name != "Attack"]
        if args.exact:
            exact_check(logs, teams)
    print(f"HighB: HighA moved {args.shift:g} m away from the goal; threshold "
          f"{DEFAULT_THRESHOLD:g} m, complete linkage\n")  # fmt: skip
    for kind in Distance:
        result = cluster_teams(teams, partition, DEFAULT_THRESHOLD, distance=kind)
        names = result.names
        print(f"**{kind.value}** (metres per defender)\n")
        print("| | " + " | ".join(names) + " |")
        print("|---" * (len(names) + 1) + "|")
        for name, row in zip(names, result.matrix, strict=True):
            print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
        groups = "; ".join(", ".join(c.team_names) for c in result.clusters.clusters)
        print(f"\nclusters: {groups}\n")
    errors = ", ".join(f"{t.name} {t.position_error:.2f} m" for t in teams)
    print(f"stated compression errors (positions): {errors}")


if __name__ == "__main__":
    main()
