"""Hierarchical clustering of opponents by the distance between their defences.

The distance between two teams is `distance.py`'s: by default Wasserstein-1 between
their defenders' positions, else the paper's EMD between block histograms (either in
mean metres a defender moves). The matrix is exactly symmetric with a zero diagonal, as
`squareform` needs. Clusters are what `linkage` + `fcluster(criterion=
"distance")` give: with complete linkage (the default) every pair of teams inside a
cluster is within the threshold, so the threshold is "the maximum distance between
clusters before merging" of the paper. Teams are sorted by name before clustering and
clusters are named c1, c2, ... by decreasing size, ties by their first team's name, so
the same logs always give the same names.

The clusters file itself is `clusters_file` (what a campaign includes with
`clusters_from:`).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents.clusters_file import (  # noqa: F401 (the Clusterer's API)
    DEFAULT_METHOD,
    DEFAULT_THRESHOLD,
    METHODS,
    UNITS,
    Cluster,
    ClusterSet,
    clusters_to_dict,
    dump_clusters,
    load_clusters,
)
from cornerfarm.common.opponents.distance import DEFAULT_DISTANCE, Distance, TeamMetric
from cornerfarm.common.opponents.distributions import TeamDistribution, Unplaced
from cornerfarm.common.opponents.partition import Partition

PARALLEL_MIN_PAIRS = 20_000
"""Below this many pairs of the block EMD (about 0.1 ms each) the matrix is computed
in-process (starting processes costs more); a W1 pair costs about ten times as much, so
positions go parallel at a tenth of it."""


@dataclass(frozen=True)
class Clustering:
    """A ClusterSet with what it was computed from: the team order and distance matrix."""

    clusters: ClusterSet
    names: tuple[str, ...]
    matrix: np.ndarray
    linkage: np.ndarray | None
    """scipy's linkage matrix (None for a single team)."""


def distance_matrix(
    teams: Sequence[TeamDistribution], metric: TeamMetric, workers: int = 1
) -> np.ndarray:
    """The distance between every pair: exactly symmetric, zero diagonal.

    With `workers` > 1 and many pairs, rows are shared among that many processes.
    """
    rows = metric.rows(teams)
    n = len(rows)
    matrix = np.zeros((n, n))
    pairs = n * (n - 1) // 2
    weight = 10 if metric.kind is Distance.POSITIONS else 1
    if workers > 1 and pairs * weight >= PARALLEL_MIN_PAIRS:
        chunks = _balanced_chunks(n, workers * 4)
        with ProcessPoolExecutor(
            max_workers=workers, initializer=_init_worker, initargs=(rows, metric)
        ) as pool:
            for chunk, values in zip(chunks, pool.map(_rows_worker, chunks), strict=True):
                for i, row in zip(chunk, values, strict=True):
                    matrix[i, i + 1 :] = row
    else:
        for i in range(n):
            matrix[i, i + 1 :] = [metric.pair(rows[i], rows[j]) for j in range(i + 1, n)]
    upper = np.triu(matrix, 1)
    return upper + upper.T


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


_WORKER_STATE: dict[str, Any] = {}


def _init_worker(rows: list[Any], metric: TeamMetric) -> None:
    _WORKER_STATE["rows"] = rows
    _WORKER_STATE["metric"] = metric


def _rows_worker(chunk: list[int]) -> list[list[float]]:
    rows, metric = _WORKER_STATE["rows"], _WORKER_STATE["metric"]
    return [[metric.pair(rows[i], rows[j]) for j in range(i + 1, len(rows))] for i in chunk]


def _balanced_chunks(n: int, parts: int) -> list[list[int]]:
    """Row indices in `parts` groups of about equal work (row i has n - 1 - i pairs)."""
    chunks: list[list[int]] = [[] for _ in range(max(1, parts))]
    for k, i in enumerate(range(n)):
        lap, pos = divmod(k, len(chunks))
        chunks[pos if lap % 2 == 0 else len(chunks) - 1 - pos].append(i)
    return [c for c in chunks if c]


def cluster_teams(
    teams: Sequence[TeamDistribution],
    partition: Partition,
    threshold: float = DEFAULT_THRESHOLD,
    method: str = DEFAULT_METHOD,
    unplaced: Sequence[Unplaced] = (),
    workers: int = 1,
    distance: Distance | str = DEFAULT_DISTANCE,
) -> Clustering:
    """Cluster teams by `distance`; see the module docstring for the rules and naming."""
    metric = TeamMetric(distance, partition)
    if not (isinstance(threshold, int | float) and math.isfinite(threshold) and threshold >= 0):
        raise InvalidInputError(f"threshold must be a finite number >= 0, got {threshold!r}")
    if method not in METHODS:
        raise InvalidInputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not teams:
        raise InvalidInputError("no team with defended corner kicks to cluster")
    ordered = sorted(teams, key=lambda t: t.name)
    names = tuple(t.name for t in ordered)
    if len(set(names)) != len(names):
        raise InvalidInputError("each team may appear only once (pool its corners first)")
    matrix = distance_matrix(ordered, metric, workers)
    if len(ordered) == 1:
        labels = np.array([1])
        tree = None
    else:
        tree = linkage(squareform(matrix, checks=True), method=method)
        labels = fcluster(tree, t=float(threshold), criterion="distance")
    groups: dict[int, list[TeamDistribution]] = {}
    for team, label in zip(ordered, labels, strict=True):
        groups.setdefault(int(label), []).append(team)
    ranked = sorted(groups.values(), key=lambda g: (-len(g), g[0].name))
    clusters = tuple(Cluster(f"c{k}", tuple(group)) for k, group in enumerate(ranked, start=1))
    return Clustering(
        ClusterSet(
            float(threshold),
            method,
            partition,
            clusters,
            tuple(unplaced),
            metric.kind,
            len(ordered[0].positions) if metric.kind is Distance.POSITIONS else 0,
        ),
        names,
        matrix,
        tree,
    )


# --- the other outputs -----------------------------------------------------------------


def write_distance_csv(path: str | Path, names: Sequence[str], matrix: np.ndarray) -> None:
    """The distance matrix as CSV: a header row of team names, then one row per team."""
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["team", *names])
        for name, row in zip(names, matrix, strict=True):
            writer.writerow([name, *(f"{v:.6f}" for v in row)])


def diameter(clustering: Clustering, cluster: Cluster) -> float:
    """The largest distance between two teams of the cluster (0 for one team)."""
    index = [clustering.names.index(n) for n in cluster.team_names]
    return float(clustering.matrix[np.ix_(index, index)].max()) if index else 0.0


def summary(clustering: Clustering) -> str:
    """The text summary printed by `cornerfarm cluster`."""
    cs = clustering.clusters
    out = [
        f"{len(clustering.names)} team(s), {cs.method} linkage, threshold {cs.threshold:g} m "
        f"({UNITS[cs.distance]}): {len(cs.clusters)} cluster(s)"
    ]
    if cs.distance is Distance.POSITIONS:
        teams = [t for c in cs.clusters for t in c.teams]
        worst = max(teams, key=lambda t: t.position_error)
        out.append(
            f"  positions compressed to {cs.support} points a team; largest stated error "
            f"{worst.position_error:.2f} m ({worst.name}): a distance is within the sum "
            "of its two teams' errors of the uncompressed one"
        )
    width = max(len(c.name) for c in cs.clusters)
    for cluster in cs.clusters:
        members = ", ".join(f"{t.name} ({t.corners})" for t in cluster.teams)
        out.append(
            f"  {cluster.name:<{width}}  {len(cluster.teams):>3} team(s)  "
            f"diameter {diameter(clustering, cluster):6.2f} m  {members}"
        )
    if len(cs.clusters) > 1:
        out.append("  nearest other cluster (largest distance between their teams):")
        for cluster in cs.clusters:
            other, gap = _nearest_cluster(clustering, cluster)
            out.append(f"  {cluster.name:<{width}}  -> {other} at {gap:.2f} m")
    for team in cs.unplaced:
        out.append(f"  not clustered: {team.name} ({team.reason})")
    return "\n".join(out)


def _nearest_cluster(clustering: Clustering, cluster: Cluster) -> tuple[str, float]:
    mine = [clustering.names.index(n) for n in cluster.team_names]
    best = ("", math.inf)
    for other in clustering.clusters.clusters:
        if other.name == cluster.name:
            continue
        theirs = [clustering.names.index(n) for n in other.team_names]
        gap = float(clustering.matrix[np.ix_(mine, theirs)].max())
        if gap < best[1]:
            best = (other.name, gap)
    return best
