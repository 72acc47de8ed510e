"""Log reading, the two distances' solvers side by side, distance matrices and clustering.

Run: python benchmarks/bench_clustering.py [--teams 100 1000] [--rcg DIR] [--workers N]

Log reading uses the real logs in ../shared/rcg (or $CORNERFARM_RCG_DIR, or --rcg) when
present, else a synthetic 6000-cycle log written to a temporary directory.

Teams for the matrices are made from the real logs' corners (seeded, so runs compare):
each team has the corners of 1 to 4 real-length games (2 to 6 corners each), drawn from
one real defence, moved by its own offset (up to 3 m) and each corner's players jittered
by 1 m. Each team is compressed as `cornerfarm cluster` does (`collect`'s support,
timed), and both distances are computed by the shipped `distance_matrix`. Without the
real logs, teams are random histograms (block EMD only).
"""

from __future__ import annotations

import argparse
import gzip
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from cornerfarm.common.opponents import positions
from cornerfarm.common.opponents.clustering import (
    PARALLEL_MIN_PAIRS,
    default_workers,
    distance_matrix,
)
from cornerfarm.common.opponents.distance import Distance, TeamMetric, w1, w1_exact
from cornerfarm.common.opponents.distributions import (
    DefendedCorner,
    TeamDistribution,
    collect,
    defended_corners,
    team_from_corners,
)
from cornerfarm.common.opponents.emd import GroundDistance, emd_linprog
from cornerfarm.common.opponents.partition import default_partition
from cornerfarm.common.opponents.rcglog import ShowFrame, read_log

REPO = Path(__file__).resolve().parents[1]


def random_distributions(n: int, seed: int = 0) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        corners = int(rng.integers(1, 40))
        base = rng.dirichlet(np.full(19, 0.3))
        out.append((sum(rng.multinomial(11, base) for _ in range(corners)) / corners).tolist())
    return out


def real_logs(explicit: Path | None) -> list[Path]:
    env = os.environ.get("CORNERFARM_RCG_DIR")
    folder = explicit or (Path(env) if env else REPO.parent / "shared" / "rcg")
    return sorted(folder.glob("*.rcg*")) if folder.is_dir() else []


def synthetic_log(folder: Path) -> Path:
    sys.path.insert(0, str(REPO))
    from tests.rcgfixtures import StagedCorner, write_log

    defence = [(51.0, -3.0 + k * 0.6) for k in range(9)] + [(10.0, 0.0), (12.0, 5.0)]
    return write_log(folder / "synthetic.rcg.gz", [StagedCorner(defence)] * 750, compress=True)


def bench_reading(logs: list[Path]) -> None:
    print("log reading (decompress + parse; 'scan' decodes no show, 'all' decodes every one)")
    for path in logs:
        data = path.read_bytes()
        raw = len(gzip.decompress(data)) if data[:2] == b"\x1f\x8b" else None
        size = raw or path.stat().st_size
        start = time.perf_counter()
        count = sum(1 for _ in read_log(path))
        scan = time.perf_counter() - start
        start = time.perf_counter()
        for event in read_log(path):
            if isinstance(event, ShowFrame):
                event.snapshot()
        full = time.perf_counter() - start
        start = time.perf_counter()
        result = collect([path], default_partition())
        corners = time.perf_counter() - start
        n_corners = sum(t.corners for t in result.teams)
        print(
            f"  {path.name:34s} {size / 1e6:6.1f} MB {count:6d} records: scan {scan:5.2f} s "
            f"({size / 1e6 / scan:5.0f} MB/s), all {full:5.2f} s ({size / 1e6 / full:4.0f} MB/s), "
            f"corners {corners:5.2f} s ({n_corners} corners)"
        )


def bench_emd(pairs: int = 400) -> None:
    ground = default_partition().ground_distance()
    solver = GroundDistance(ground)
    xs = random_distributions(2 * pairs, seed=1)
    start = time.perf_counter()
    ours = [solver.emd(xs[2 * k], xs[2 * k + 1]) for k in range(pairs)]
    simplex = (time.perf_counter() - start) / pairs
    start = time.perf_counter()
    highs = [emd_linprog(xs[2 * k], xs[2 * k + 1], ground) for k in range(pairs)]
    lp = (time.perf_counter() - start) / pairs
    worst = max(abs(a - b) for a, b in zip(ours, highs, strict=True))
    print(
        f"EMD per pair: transportation simplex {simplex * 1e6:6.0f} us, "
        f"HiGHS (linprog) {lp * 1e6:6.0f} us, ratio {lp / simplex:4.1f}x; "
        f"largest difference {worst:.1e} m"
    )


def real_corners(logs: list[Path]) -> list[list[DefendedCorner]]:
    """The real logs' corners, one list per defending team and log."""
    out = []
    for path in logs:
        by_team: dict[str, list[DefendedCorner]] = {}
        for corner in defended_corners(read_log(path)):
            by_team.setdefault(corner.defender, []).append(corner)
        out += [c for c in by_team.values() if len(c) >= 2]
    return out


def made_teams(sources: list[list[DefendedCorner]], n: int, seed: int) -> list[TeamDistribution]:
    """`n` teams of 1-4 real-length games (see the module docstring), compressed as
    `collect` compresses them (`team_from_corners`, its support for n teams)."""
    rng = np.random.default_rng(seed)
    partition = default_partition()
    size = positions.support_for(n)
    teams = []
    for index in range(n):
        source = sources[int(rng.integers(len(sources)))]
        offset = rng.uniform(-3.0, 3.0, size=2)
        corners = []
        for _ in range(int(rng.integers(1, 5))):
            for _ in range(int(rng.integers(2, 7))):
                real = source[int(rng.integers(len(source)))]
                moved = (
                    np.asarray(real.positions)
                    + offset
                    + rng.normal(0, 1.0, (len(real.positions), 2))
                )
                corners.append(
                    DefendedCorner("", 0, f"t{index}", "", tuple(map(tuple, moved)), real.players)
                )
        teams.append(team_from_corners(f"t{index}", corners, partition, size))
    return teams


def bench_exact(sources: list[list[DefendedCorner]], pairs: int = 20) -> None:
    """The compressed distance against the uncompressed one (HiGHS) on made teams."""
    rng = np.random.default_rng(3)
    worst, bound, lp, fast = 0.0, 0.0, 0.0, 0.0
    for _ in range(pairs):
        a, b = (sources[int(rng.integers(len(sources)))] for _ in range(2))
        ta = [c for c in a[: int(rng.integers(2, 21))]]
        tb = [c for c in b[: int(rng.integers(2, 21))]]
        pa = positions.pooled([c.positions for c in ta], [c.players for c in ta])
        pb = positions.pooled([c.positions for c in tb], [c.players for c in tb])
        sa, sb = positions.compress_team(pa), positions.compress_team(pb)
        start = time.perf_counter()
        exact = w1_exact(pa.points, pa.weights, pb.points, pb.weights)
        lp += time.perf_counter() - start
        start = time.perf_counter()
        compressed = w1(sa.points, sb.points)
        fast += time.perf_counter() - start
        worst = max(worst, abs(exact - compressed))
        bound = max(bound, sa.error + sb.error)
    print(
        f"W1 per pair of real teams (2-20 corners): uncompressed (HiGHS) "
        f"{lp / pairs * 1e3:7.1f} ms, compressed to {positions.SUPPORT_POINTS} points "
        f"{fast / pairs * 1e3:5.2f} ms, ratio {lp / fast:5.0f}x; largest |difference| "
        f"{worst:.3f} m (stated bound up to {bound:.2f} m)"
    )


def bench_matrix(sizes: list[int], workers: int, sources: list[list[DefendedCorner]]) -> None:
    partition = default_partition()
    kinds = list(Distance) if sources else [Distance.BLOCKS]
    for n in sizes:
        start = time.perf_counter()
        if sources:
            teams = made_teams(sources, n, seed=n)
        else:
            teams = [
                TeamDistribution(f"t{i}", 1, tuple(d))
                for i, d in enumerate(random_distributions(n, seed=n))
            ]
        made = time.perf_counter() - start
        pairs = n * (n - 1) // 2
        print(f"{n:5d} teams, {pairs:7d} pairs (teams made and compressed in {made:5.2f} s):")
        runs = [(kind, teams, kind.value) for kind in kinds]
        if sources:  # the histograms of earlier runs, for a figure comparable with them
            histograms = [
                TeamDistribution(f"t{i}", 1, tuple(d))
                for i, d in enumerate(random_distributions(n, seed=n))
            ]
            runs.append((Distance.BLOCKS, histograms, "blocks (random histograms)"))
        for kind, teams, name in runs:
            metric = TeamMetric(kind, partition)
            timings = {}
            weight = 10 if kind is Distance.POSITIONS else 1
            for w in sorted({1, workers}) if pairs * weight >= PARALLEL_MIN_PAIRS else [1]:
                start = time.perf_counter()
                matrix = distance_matrix(teams, metric, workers=w)
                timings[w] = time.perf_counter() - start
            start = time.perf_counter()
            tree = linkage(squareform(matrix), method="complete")
            labels = fcluster(tree, t=3.0, criterion="distance")
            clustering = time.perf_counter() - start
            parts = ", ".join(
                f"{w} process(es) {t:7.2f} s ({t / pairs * 1e6:4.0f} us/pair)"
                for w, t in timings.items()
            )
            support = f"{len(teams[0].positions)} points" if kind is Distance.POSITIONS else ""
            print(
                f"  {name:28s}{support:12s} matrix {parts}; linkage + fcluster "
                f"{clustering * 1e3:6.1f} ms ({labels.max()} clusters at 3 m)",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--teams", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--rcg", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = real_logs(args.rcg) or [synthetic_log(Path(tmp))]
        bench_reading(logs)
    sources = real_corners(real_logs(args.rcg))
    bench_emd()
    if sources:
        bench_exact(sources)
    bench_matrix(args.teams, args.workers, sources)


if __name__ == "__main__":
    main()
