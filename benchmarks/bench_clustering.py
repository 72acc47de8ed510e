"""Log reading speed, EMD solvers side by side, distance matrix and clustering time.

Run: python benchmarks/bench_clustering.py [--teams 100 1000] [--rcg DIR]

Log reading uses the real logs in ../shared/rcg (or $CORNERFARM_RCG_DIR, or --rcg) when
present, else a synthetic 6000-cycle log written to a temporary directory. Team
distributions for the matrix are random mean histograms of 11 players over the default
19 blocks (1-40 corners each), seeded, so runs are comparable.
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

from cornerfarm.common.opponents.clustering import (
    PARALLEL_MIN_PAIRS,
    default_workers,
    distance_matrix,
)
from cornerfarm.common.opponents.distributions import collect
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


def bench_matrix(sizes: list[int], workers: int) -> None:
    ground = default_partition().ground_distance()
    for n in sizes:
        xs = random_distributions(n, seed=n)
        timings = {}
        pairs = n * (n - 1) // 2
        for w in sorted({1, workers}) if pairs >= PARALLEL_MIN_PAIRS else [1]:
            start = time.perf_counter()
            matrix = distance_matrix(xs, ground, workers=w)
            timings[w] = time.perf_counter() - start
        start = time.perf_counter()
        tree = linkage(squareform(matrix), method="complete")
        labels = fcluster(tree, t=3.0, criterion="distance")
        clustering = time.perf_counter() - start
        parts = ", ".join(
            f"{w} process(es) {t:7.2f} s ({t / pairs * 1e6:4.0f} us/pair)"
            for w, t in timings.items()
        )
        print(
            f"{n:5d} teams, {pairs:7d} pairs: matrix {parts}; "
            f"linkage + fcluster {clustering * 1e3:6.1f} ms ({labels.max()} clusters at 3 m)"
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
    bench_emd()
    bench_matrix(args.teams, args.workers)


if __name__ == "__main__":
    main()
