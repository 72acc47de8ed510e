"""`cornerfarm select`: the formation to use against an opponent (by name, log or live)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from cornerfarm.cli import exitcodes
from cornerfarm.cli.busopts import add_bus_options, client_bus
from cornerfarm.common.bus import open_session
from cornerfarm.common.errors import SelectionError, UsageError
from cornerfarm.common.keys import Keys
from cornerfarm.common.situations import SITUATIONS, Situation
from cornerfarm.selector.data import read_db, select, studied_situations
from cornerfarm.selector.live import LivePlacement, LivePlacer, watch
from cornerfarm.selector.placement import formation_path

PRINT_CHOICES = ("text", "formation", "formation-dir", "json")


def register(subparsers: argparse._SubParsersAction) -> None:
    select = subparsers.add_parser(
        "select",
        help="the formation to use against an opponent",
        description="A known opponent gets its cluster's formation; an unknown one is "
        "placed in the nearest cluster from a game log it played. In a campaign of several "
        "set plays, --team prints the whole strategy (a formation per set play) unless "
        "--situation names one.",
    )
    select.add_argument("--db", required=True, type=Path, help="the campaign database")
    select.add_argument("--team", default=None, help="the opponent's team name")
    select.add_argument("--log", type=Path, default=None, help="a game log the opponent played")
    select.add_argument(
        "--situation",
        choices=SITUATIONS,
        default=None,
        help="the set play to answer for (default: every set play of the campaign with "
        "--team; corner kicks otherwise)",
    )
    select.add_argument(
        "--us", default=None, help="our team name, to tell the opponent in --log or --live"
    )
    select.add_argument(
        "--live",
        default=None,
        metavar="HOST:PORT",
        help="watch a running rcssserver as a monitor (its player port) and place the "
        "opponent after every set play it defends (corners, and the others the campaign "
        "studies); also published on the bus with --connect (PREFIX/select/live/TEAM)",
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
    situations = (
        [Situation(args.situation)]
        if args.situation is not None
        else studied_situations(args.db)
        if args.log is None
        else [Situation.CORNER_KICK]
    )
    if len(situations) > 1:
        return _print_strategy(args, situations)
    selection = select(args.db, team=args.team, log=args.log, us=args.us, situation=situations[0])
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


def _print_strategy(args: argparse.Namespace, situations: list[Situation]) -> int:
    """A known team's formation for every set play of the campaign."""
    selections = [select(args.db, team=args.team, situation=s) for s in situations]
    if args.output == "json":
        print(json.dumps([sel.to_dict() for sel in selections], indent=2))
        return exitcodes.OK
    for situation, sel in zip(situations, selections, strict=True):
        if args.output == "formation":
            print(f"{situation} {sel.formation}")
        elif args.output == "formation-dir":
            print(f"{situation} {sel.formation_path or '-'}")
        else:
            print(f"== {situation}\n{sel.describe()}")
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
    watched = (
        [Situation(args.situation)] if args.situation is not None else studied_situations(args.db)
    )
    everything = {s: read_db(args.db, s) for s in watched}
    data = next(iter(everything.values()))
    if args.output == "formation-dir":
        lacking = [name for name, spec in data.formations.items() if not formation_path(spec)]
        if lacking:  # said now, not at the first corner of the match
            raise SelectionError(
                f"formation(s) {', '.join(map(repr, sorted(lacking)))} have no formation_dir "
                "or formation_file in the campaign; use --print formation"
            )
    placer = LivePlacer(everything, team=args.team, us=args.us)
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
