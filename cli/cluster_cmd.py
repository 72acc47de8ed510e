"""`cornerfarm cluster` (logs -> clusters file) and `cornerfarm select` (opponent -> formation)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cornerfarm.cli import exitcodes
from cornerfarm.common.errors import ConfigError, SelectionError
from cornerfarm.common.opponents.clustering import (
    DEFAULT_METHOD,
    DEFAULT_THRESHOLD,
    METHODS,
    cluster_teams,
    default_workers,
    dump_clusters,
    summary,
    write_distance_csv,
)
from cornerfarm.common.opponents.distributions import collect
from cornerfarm.common.opponents.partition import Partition, default_partition
from cornerfarm.common.yamlsource import load_with_lines
from cornerfarm.coordinator.selector import select

PRINT_CHOICES = ("text", "formation", "formation-dir", "json")


def register(subparsers: argparse._SubParsersAction) -> None:
    cluster = subparsers.add_parser(
        "cluster",
        help="group opponents by their corner-kick defence, from game logs",
        description="Read rcssserver game logs (text ULG4/5/6 or JSON, plain or gzipped; "
        "directories are searched for *.rcg[.gz]), compute each team's defending "
        "distribution at corner kicks, and cluster the teams by EMD.",
    )
    cluster.add_argument("logs", nargs="+", metavar="LOG", help="game logs or directories")
    cluster.add_argument(
        "--threshold",
        type=float,
        default=DEFAULT_THRESHOLD,
        help=f"largest distance (mean EMD, metres) between clusters that are merged "
        f"(default {DEFAULT_THRESHOLD:g})",
    )
    cluster.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help="linkage")
    cluster.add_argument(
        "--out", type=Path, default=Path("clusters.yaml"), help="clusters file to write"
    )
    cluster.add_argument(
        "--matrix",
        type=Path,
        default=None,
        help="distance matrix CSV to write (default: distances.csv beside --out)",
    )
    cluster.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write PNGs here")
    cluster.add_argument(
        "--partition", type=Path, default=None, help="YAML file with a 'partition' mapping"
    )
    cluster.add_argument(
        "--workers", type=int, default=None, help="processes for a large distance matrix"
    )
    cluster.set_defaults(func=run_cluster)

    select = subparsers.add_parser(
        "select",
        help="the formation to use against an opponent",
        description="A known opponent gets its cluster's formation; an unknown one is "
        "placed in the nearest cluster from a game log it played.",
    )
    select.add_argument("--db", required=True, type=Path, help="the campaign database")
    select.add_argument("--team", default=None, help="the opponent's team name")
    select.add_argument("--log", type=Path, default=None, help="a game log the opponent played")
    select.add_argument("--us", default=None, help="our team name, to tell the opponent in --log")
    select.add_argument(
        "--print",
        dest="output",
        choices=PRINT_CHOICES,
        default="text",
        help="text (default); formation: its name only; formation-dir: its formation "
        "directory or file as the campaign gives it; json: everything",
    )
    select.set_defaults(func=run_select)


def run_cluster(args: argparse.Namespace) -> int:
    partition = _partition(args.partition) if args.partition else default_partition()
    collection = collect(args.logs, partition)
    for problem in collection.problems:
        print(f"cornerfarm: skipped {problem.message}", file=sys.stderr)
    workers = args.workers if args.workers is not None else default_workers()
    clustering = cluster_teams(
        collection.teams, partition, args.threshold, args.method, collection.unplaced, workers
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    dump_clusters(clustering.clusters, args.out)
    matrix_path = args.matrix or args.out.with_name("distances.csv")
    write_distance_csv(matrix_path, clustering.names, clustering.matrix)
    written = [args.out, matrix_path]
    if args.plot is not None:
        from cornerfarm.coordinator.plots import clusters as cluster_plots

        written += [
            cluster_plots.plot_dendrogram(clustering, args.plot / "dendrogram.png"),
            cluster_plots.plot_heatmap(clustering, args.plot / "distances.png"),
            cluster_plots.plot_partition(partition, args.plot / "partition.png"),
        ]
    print(
        f"{collection.logs_read} log(s) read, {len(collection.problems)} skipped; "
        f"{len(collection.teams)} team(s) with defended corner kicks, "
        f"{len(collection.unplaced)} without"
    )
    print(summary(clustering))
    print("wrote " + ", ".join(str(p) for p in written))
    return exitcodes.OK


def _partition(path: Path) -> Partition:
    data, lines = load_with_lines(path)
    if not isinstance(data, dict) or "partition" not in data:
        raise ConfigError(f"{lines.where(())}: expected a mapping with a 'partition' key")
    return Partition.from_dict(data["partition"], f"{lines.where(('partition',))}")


def run_select(args: argparse.Namespace) -> int:
    if args.team is None and args.log is None:
        print("cornerfarm select: give --team NAME or --log GAME.rcg (or both)", file=sys.stderr)
        return exitcodes.USAGE
    selection = select(args.db, team=args.team, log=args.log, us=args.us)
    if args.output == "formation":
        print(selection.formation)
    elif args.output == "formation-dir":
        path = selection.formation_path
        if path is None:
            raise SelectionError(
                f"formation {selection.formation!r} has no formation_dir or formation_file "
                "in the campaign; use --print formation"
            )
        print(path)
    elif args.output == "json":
        print(json.dumps(selection.to_dict(), indent=2))
    else:
        print(selection.describe())
    return exitcodes.OK
