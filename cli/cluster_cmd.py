"""`cornerfarm cluster`: game logs to a clusters file (distances, hierarchical clustering)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from cornerfarm.cli import argtypes, exitcodes
from cornerfarm.cli.paths import plot_directory, replaceable
from cornerfarm.common.errors import ConfigError, InvalidInputError, UsageError
from cornerfarm.common.opponents.clustering import (
    DEFAULT_METHOD,
    DEFAULT_THRESHOLD,
    METHODS,
    Clustering,
    cluster_teams,
    default_workers,
    dump_clusters,
    summary,
    write_distance_csv,
)
from cornerfarm.common.opponents.clusters_file import load_all_clusters
from cornerfarm.common.opponents.distance import DEFAULT_DISTANCE, Distance
from cornerfarm.common.opponents.distributions import LOG_SUFFIXES, Collection, collect
from cornerfarm.common.opponents.partition import Partition, default_partition
from cornerfarm.common.opponents.positions import LARGE_SET, LARGE_SET_SUPPORT, SUPPORT_POINTS
from cornerfarm.common.situations import PLURALS, SITUATIONS, Situation, one
from cornerfarm.common.yamlsource import load_with_lines


def register(subparsers: argparse._SubParsersAction) -> None:
    cluster = subparsers.add_parser(
        "cluster",
        help="group opponents by their corner-kick defence, from game logs",
        description="Read rcssserver game logs (text ULG4/5/6 or JSON, plain or gzipped; "
        "directories are searched for *.rcg, *.json and their .gz), compute each team's "
        "defence at corner kicks (or at the set plays --situation names), and cluster the "
        "teams by the distance between defences (W1 between defenders' positions by "
        "default, or the paper's EMD between blocks). Several --situation: one clustering "
        "per set play in one clusters file.",
    )
    cluster.add_argument("logs", nargs="+", metavar="LOG", help="game logs or directories")
    cluster.add_argument(
        "--threshold",
        type=argtypes.non_negative,
        default=DEFAULT_THRESHOLD,
        help=f"largest distance (metres per defender) between clusters that are merged "
        f"(default {DEFAULT_THRESHOLD:g})",
    )
    cluster.add_argument(
        "--distance",
        choices=[d.value for d in Distance],
        default=DEFAULT_DISTANCE.value,
        help="positions (default): W1 between the defenders' positions, no partition; "
        "blocks: the paper's EMD between block histograms",
    )
    cluster.add_argument(
        "--support",
        type=argtypes.positive_int,
        default=None,
        metavar="N",
        help=f"points each team's positions are compressed to (default {SUPPORT_POINTS}, "
        f"{LARGE_SET_SUPPORT} above {LARGE_SET} teams)",
    )
    cluster.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help="linkage")
    cluster.add_argument(
        "--situation",
        action="append",
        choices=SITUATIONS,
        default=None,
        help="a set play to cluster teams at (repeat for several; default corner_kick); "
        "positions are taken relative to the ball for all but corner kicks",
    )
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
        "--force",
        action="store_true",
        help="replace --out or --matrix even if they are not files cornerfarm cluster wrote",
    )
    cluster.add_argument(
        "--partition", type=Path, default=None, help="YAML file with a 'partition' mapping"
    )
    cluster.add_argument(
        "--workers",
        type=argtypes.positive_int,
        default=None,
        help="processes for a large distance matrix",
    )
    cluster.set_defaults(func=run_cluster)


def _nothing_to_cluster(
    logs: list[Path], collection: Collection, situation: Situation = Situation.CORNER_KICK
) -> str:
    """Why no team has a distribution: no log found, none readable, or no set play of
    `situation` in them."""
    found = collection.logs_read + len(collection.problems)
    if found == 0:
        patterns = ", ".join(f"*{suffix}" for suffix in LOG_SUFFIXES)
        given = ", ".join(map(str, logs))
        return f"no game log in {given} (directories are searched for {patterns})"
    plays = PLURALS[situation]
    if collection.logs_read == 0:
        which = "the log is not" if found == 1 else f"none of the {found} logs is"
        return f"no team with defended {plays} to cluster: {which} readable"
    logs, teams = collection.logs_read, len(collection.unplaced)
    one_of_them = f"a {one(situation)}"
    where = "" if situation == Situation.CORNER_KICK else " in the attacking half"
    return (
        f"no team with defended {plays} to cluster: {_count(logs, 'log')} read, "
        f"{_count(teams, 'team')} named, none defending {one_of_them}{where}"
    )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def run_cluster(args: argparse.Namespace) -> int:
    partition = _partition(args.partition) if args.partition else default_partition()
    situations = [Situation(s) for s in dict.fromkeys(args.situation or [Situation.CORNER_KICK])]
    if args.distance == Distance.BLOCKS and situations != [Situation.CORNER_KICK]:
        raise UsageError(
            "--distance blocks counts players in blocks of the corner frame; cluster other "
            "set plays with --distance positions"
        )
    if args.plot is not None:
        plot_directory(args.plot, "--plot")
    matrix_path = args.matrix or args.out.with_name("distances.csv")
    matrices = {s: _matrix_path(matrix_path, s, situations) for s in situations}
    if args.out.resolve() in {m.resolve() for m in matrices.values()}:
        raise UsageError(f"--out and --matrix are both {args.out}; give them different paths")
    replaceable(args.out, _clusters_file, args.force, "--out")
    for path in matrices.values():
        replaceable(path, _distance_csv, args.force, "--matrix")
    workers = args.workers if args.workers is not None else default_workers()
    clusterings = {}
    for situation in situations:
        collection = collect(args.logs, partition, args.support, situation)
        if situation == situations[0]:
            for problem in collection.problems:
                print(f"cornerfarm: skipped {problem.message}", file=sys.stderr)
        if not collection.teams:
            raise InvalidInputError(_nothing_to_cluster(args.logs, collection, situation))
        clusterings[situation] = (
            collection,
            cluster_teams(
                collection.teams,
                partition,
                args.threshold,
                args.method,
                collection.unplaced,
                workers,
                args.distance,
            ),
        )
    # Every file is written whole beside its place, then moved in: a run that fails
    # leaves the previous ones as they were, and no file cut short looks complete.
    staged = {args.out: _part(args.out), **{m: _part(m) for m in matrices.values()}}
    try:
        for path in staged:
            path.parent.mkdir(parents=True, exist_ok=True)
        dump_clusters({s: c.clusters for s, (_, c) in clusterings.items()}, staged[args.out])
        written = [args.out]
        for situation, (_, clustering) in clusterings.items():
            matrix = matrices[situation]
            write_distance_csv(staged[matrix], clustering.names, clustering.matrix)
            written.append(matrix)
        if args.plot is not None:
            written += _plots(clusterings, partition, args.plot, situations)
        for path, part in staged.items():
            os.replace(part, path)
    finally:
        for part in staged.values():
            part.unlink(missing_ok=True)
    for situation, (collection, clustering) in clusterings.items():
        if len(situations) > 1:
            print(f"== {situation}")
        print(
            f"{collection.logs_read} log(s) read, {len(collection.problems)} skipped; "
            f"{len(collection.teams)} team(s) with defended {PLURALS[situation]}, "
            f"{len(collection.unplaced)} without"
        )
        print(summary(clustering))
    print("wrote " + ", ".join(str(p) for p in written))
    return exitcodes.OK


def _matrix_path(path: Path, situation: Situation, situations: list[Situation]) -> Path:
    """The distance matrix of one set play: --matrix itself for one, NAME-SITUATION.csv
    beside it for several."""
    if len(situations) == 1:
        return path
    return path.with_name(f"{path.stem}-{situation}{path.suffix}")


def _plots(
    clusterings: dict[Situation, tuple[Collection, Clustering]],
    partition: Partition,
    directory: Path,
    situations: list[Situation],
) -> list[Path]:
    from cornerfarm.cli.figures import save_all
    from cornerfarm.common.opponents import figures

    written = []
    for situation, (_, clustering) in clusterings.items():
        prefix = "" if len(situations) == 1 else f"{situation}-"
        written += save_all(
            {
                f"{prefix}dendrogram": figures.dendrogram_figure(clustering),
                f"{prefix}distances": figures.heatmap_figure(clustering),
            },
            directory,
        )
    return written + save_all({"partition": figures.partition_figure(partition)}, directory)


def _part(path: Path) -> Path:
    """Where `path` is written before it is moved in (the same directory)."""
    return path.with_name(f".{path.name}.part")


def _clusters_file(path: Path) -> bool:
    """Whether `path` is a clusters file (one that `cornerfarm cluster` wrote)."""
    try:
        load_all_clusters(path)
    except (ConfigError, OSError, TypeError, ValueError):  # YAML no clusters file holds
        return False
    return True


def _distance_csv(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8") as handle:
            return handle.readline().startswith("team,")
    except (OSError, UnicodeDecodeError):
        return False


def _partition(path: Path) -> Partition:
    data, lines = load_with_lines(path)
    if not isinstance(data, dict) or "partition" not in data:
        raise ConfigError(f"{lines.where(())}: expected a mapping with a 'partition' key")
    return Partition.from_dict(data["partition"], f"{lines.where(('partition',))}")
