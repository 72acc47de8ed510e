"""`cornerfarm cluster` (logs -> clusters file) and `cornerfarm select` (opponent -> formation)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

from cornerfarm.cli import argtypes, exitcodes
from cornerfarm.cli.busopts import add_bus_options, client_bus
from cornerfarm.cli.paths import plot_directory, replaceable
from cornerfarm.common.bus import open_session
from cornerfarm.common.errors import ConfigError, InvalidInputError, SelectionError, UsageError
from cornerfarm.common.keys import Keys
from cornerfarm.common.opponents.clustering import (
    DEFAULT_METHOD,
    DEFAULT_THRESHOLD,
    METHODS,
    cluster_teams,
    default_workers,
    dump_clusters,
    load_clusters,
    summary,
    write_distance_csv,
)
from cornerfarm.common.opponents.distance import DEFAULT_DISTANCE, Distance
from cornerfarm.common.opponents.distributions import LOG_SUFFIXES, Collection, collect
from cornerfarm.common.opponents.partition import Partition, default_partition
from cornerfarm.common.opponents.positions import LARGE_SET, LARGE_SET_SUPPORT, SUPPORT_POINTS
from cornerfarm.common.yamlsource import load_with_lines
from cornerfarm.selector.data import read_db, select
from cornerfarm.selector.live import LivePlacement, LivePlacer, watch
from cornerfarm.selector.placement import formation_path

PRINT_CHOICES = ("text", "formation", "formation-dir", "json")


def register(subparsers: argparse._SubParsersAction) -> None:
    cluster = subparsers.add_parser(
        "cluster",
        help="group opponents by their corner-kick defence, from game logs",
        description="Read rcssserver game logs (text ULG4/5/6 or JSON, plain or gzipped; "
        "directories are searched for *.rcg, *.json and their .gz), compute each team's defending "
        "defence at corner kicks, and cluster the teams by the distance between "
        "defences (W1 between defenders' positions by default, or the paper's EMD "
        "between blocks).",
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

    select = subparsers.add_parser(
        "select",
        help="the formation to use against an opponent",
        description="A known opponent gets its cluster's formation; an unknown one is "
        "placed in the nearest cluster from a game log it played.",
    )
    select.add_argument("--db", required=True, type=Path, help="the campaign database")
    select.add_argument("--team", default=None, help="the opponent's team name")
    select.add_argument("--log", type=Path, default=None, help="a game log the opponent played")
    select.add_argument(
        "--us", default=None, help="our team name, to tell the opponent in --log or --live"
    )
    select.add_argument(
        "--live",
        default=None,
        metavar="HOST:PORT",
        help="watch a running rcssserver as a monitor (its player port) and place the "
        "opponent after every corner kick it defends; also published on the bus with "
        "--connect (PREFIX/select/live/TEAM)",
    )
    add_bus_options(select, connect_required=False)
    select.add_argument(
        "--print",
        dest="output",
        choices=PRINT_CHOICES,
        default="text",
        help="text (default); formation: its name only; formation-dir: its formation "
        "directory or file as the campaign gives it; json: everything",
    )
    select.set_defaults(func=run_select)


def _nothing_to_cluster(logs: list[Path], collection: Collection) -> str:
    """Why no team has a distribution: no log found, none readable, or no corner in them."""
    found = collection.logs_read + len(collection.problems)
    if found == 0:
        patterns = ", ".join(f"*{suffix}" for suffix in LOG_SUFFIXES)
        given = ", ".join(map(str, logs))
        return f"no game log in {given} (directories are searched for {patterns})"
    if collection.logs_read == 0:
        which = "the log is not" if found == 1 else f"none of the {found} logs is"
        return f"no team with defended corner kicks to cluster: {which} readable"
    logs, teams = collection.logs_read, len(collection.unplaced)
    return (
        f"no team with defended corner kicks to cluster: {_count(logs, 'log')} read, "
        f"{_count(teams, 'team')} named, none defending a corner kick"
    )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def run_cluster(args: argparse.Namespace) -> int:
    partition = _partition(args.partition) if args.partition else default_partition()
    if args.plot is not None:
        plot_directory(args.plot, "--plot")
    matrix_path = args.matrix or args.out.with_name("distances.csv")
    if matrix_path.resolve() == args.out.resolve():
        raise UsageError(f"--out and --matrix are both {args.out}; give them different paths")
    replaceable(args.out, _clusters_file, args.force, "--out")
    replaceable(matrix_path, _distance_csv, args.force, "--matrix")
    collection = collect(args.logs, partition, args.support)
    for problem in collection.problems:
        print(f"cornerfarm: skipped {problem.message}", file=sys.stderr)
    if not collection.teams:
        raise InvalidInputError(_nothing_to_cluster(args.logs, collection))
    workers = args.workers if args.workers is not None else default_workers()
    clustering = cluster_teams(
        collection.teams,
        partition,
        args.threshold,
        args.method,
        collection.unplaced,
        workers,
        args.distance,
    )
    # Both files are written whole beside their places, then moved in: a run that fails
    # leaves the previous pair as it was, and no file cut short looks complete.
    staged = {args.out: _part(args.out), matrix_path: _part(matrix_path)}
    try:
        for path in staged:
            path.parent.mkdir(parents=True, exist_ok=True)
        dump_clusters(clustering.clusters, staged[args.out])
        write_distance_csv(staged[matrix_path], clustering.names, clustering.matrix)
        written = [args.out, matrix_path]
        if args.plot is not None:
            from cornerfarm.coordinator.plots import clusters as cluster_plots

            written += [
                cluster_plots.plot_dendrogram(clustering, args.plot / "dendrogram.png"),
                cluster_plots.plot_heatmap(clustering, args.plot / "distances.png"),
                cluster_plots.plot_partition(partition, args.plot / "partition.png"),
            ]
        for path, part in staged.items():
            os.replace(part, path)
    finally:
        for part in staged.values():
            part.unlink(missing_ok=True)
    print(
        f"{collection.logs_read} log(s) read, {len(collection.problems)} skipped; "
        f"{len(collection.teams)} team(s) with defended corner kicks, "
        f"{len(collection.unplaced)} without"
    )
    print(summary(clustering))
    print("wrote " + ", ".join(str(p) for p in written))
    return exitcodes.OK


def _part(path: Path) -> Path:
    """Where `path` is written before it is moved in (the same directory)."""
    return path.with_name(f".{path.name}.part")


def _clusters_file(path: Path) -> bool:
    """Whether `path` is a clusters file (one that `cornerfarm cluster` wrote)."""
    try:
        load_clusters(path)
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


def run_select(args: argparse.Namespace) -> int:
    if args.log is not None and args.live is not None:
        raise UsageError("give --log GAME.rcg (after a match) or --live HOST:PORT (during one)")
    if args.log is not None and args.log.is_dir():
        raise UsageError(f"--log {args.log} is a directory; give one game log the opponent played")
    if args.live is not None:
        return run_live(args)
    if args.team is None and args.log is None:
        print(
            "cornerfarm select: give --team NAME, --log GAME.rcg or --live HOST:PORT",
            file=sys.stderr,
        )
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


def run_live(args: argparse.Namespace) -> int:
    host, sep, port = args.live.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        print(f"cornerfarm select: --live takes HOST:PORT, got {args.live!r}", file=sys.stderr)
        return exitcodes.USAGE
    if args.us is None and args.team is None:
        print(
            "cornerfarm select: --live needs --us OURS (or --team THEIRS): at the "
            "opponent's corners our own team defends, and would be placed too",
            file=sys.stderr,
        )
        return exitcodes.USAGE
    data = read_db(args.db)
    if args.output == "formation-dir":
        lacking = [name for name, spec in data.formations.items() if not formation_path(spec)]
        if lacking:  # said now, not at the first corner of the match
            raise SelectionError(
                f"formation(s) {', '.join(map(repr, sorted(lacking)))} have no formation_dir "
                "or formation_file in the campaign; use --print formation"
            )
    placer = LivePlacer(data, team=args.team, us=args.us)
    keys = Keys(args.prefix)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(client_bus(args))) if args.connect else None

        def announce(placement: LivePlacement) -> None:
            body = placement.to_dict()
            if args.output == "json":
                print(json.dumps(body), flush=True)
            elif args.output == "formation":
                print(placement.selection.formation, flush=True)
            elif args.output == "formation-dir":  # every formation has one (checked)
                print(placement.selection.formation_path, flush=True)
            else:
                print(placement.describe(), flush=True)
            if session is not None:
                session.put(keys.select_live(placement.selection.team), json.dumps(body))

        print(f"watching {host}:{port} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        placed = watch(host, int(port), placer, announce)
    print(f"match over: {placed} placement(s)", file=sys.stderr)
    return exitcodes.OK
