"""`cornerfarm table`: the association table, from a database or the bus."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from cornerfarm.cli import exitcodes
from cornerfarm.cli.busopts import add_bus_options, client_bus
from cornerfarm.cli.paths import replaceable
from cornerfarm.common.bus import BusConfig, ask_until_answered, open_session
from cornerfarm.common.errors import BusError, UsageError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.table import (
    FORMATS,
    PER_TEAM_COLUMNS,
    STRATEGY_COLUMNS,
    is_rendered,
    render,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "table",
        help="the association table (cluster -> formation)",
        description="The association table: per cluster (and set play), the formation "
        "chosen, its posterior mean and HDI, and the games behind it; or, with --per-team, "
        "the teams whose own best differs; or, with --strategy, each team's formation "
        "for every set play.",
    )
    add_bus_options(p, connect_required=False)
    p.add_argument("--db", type=Path, default=None, help="read from a campaign database")
    p.add_argument("--format", choices=FORMATS, default="text", help="text (default), csv, "
                   "json or markdown")  # fmt: skip
    p.add_argument(
        "--per-team",
        action="store_true",
        help="teams whose own best formation differs from their cluster's",
    )
    p.add_argument(
        "--strategy",
        action="store_true",
        help="per opponent team, the formation for each set play, with its evidence",
    )
    p.add_argument("--team", default=None, help="with --strategy: this team's rows only")
    p.add_argument("--out", type=Path, default=None, help="write to a file instead of stdout")
    p.add_argument(
        "--force", action="store_true", help="replace --out even if table did not write it"
    )
    p.set_defaults(func=cmd_table)


def cmd_table(args: argparse.Namespace) -> int:
    from cornerfarm.coordinator.store import Store

    if args.db is None and not args.connect:
        print("cornerfarm table: give --db PATH or --connect ENDPOINT", file=sys.stderr)
        return exitcodes.USAGE
    if args.per_team and args.strategy:
        raise UsageError("give --per-team or --strategy, not both")
    if args.team is not None and not args.strategy:
        raise UsageError("--team selects rows of the strategy table: give --strategy too")
    if args.out is not None:
        replaceable(args.out, _a_table, args.force, "--out")
    if args.db is not None:
        store = Store.read_only(args.db)
        try:
            mass = json.loads(store.meta("mass") or "0.95")
            table = _read(store, mass, args)
            folded = sum(games for games, _, _ in store.posteriors().values())
        finally:
            store.close()
    else:
        for flag, given in (("--per-team", args.per_team), ("--strategy", args.strategy)):
            if given:
                raise UsageError(f"{flag} reads the ledger: use --db PATH, not --connect")
        table = fetch_table(client_bus(args), args.prefix)
        folded = None
    columns = PER_TEAM_COLUMNS if args.per_team else STRATEGY_COLUMNS if args.strategy else None
    text = render(table, args.format, columns)
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")
    if not table["rows"]:
        what = (
            f"no team {args.team!r} is played in this campaign"
            if args.team is not None
            else "no game folded yet"
            if folded == 0
            else "no team's own best differs from its cluster's"
            if args.per_team
            else "no rows yet"
        )
        print(f"cornerfarm table: empty: {what}", file=sys.stderr)
        return exitcodes.NOT_FOUND
    return exitcodes.OK


def _read(store: Any, mass: float, args: argparse.Namespace) -> dict[str, Any]:
    from cornerfarm.coordinator.strategy import strategy_table
    from cornerfarm.coordinator.table import association_table, per_team_table

    if args.per_team:
        return per_team_table(store, mass)
    if args.strategy:
        return strategy_table(store, mass, args.team)
    return association_table(store, mass)


MAX_TABLE_BYTES = 64 * 1024 * 1024
"""A file larger than this at --out is no table that `table` wrote."""


def _a_table(path: Path) -> bool:
    """Whether `path` holds a table that `cornerfarm table` wrote (any format)."""
    try:
        if path.stat().st_size > MAX_TABLE_BYTES:
            return False
        return is_rendered(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return False


def fetch_table(bus: BusConfig, prefix: str, timeout: float = 5.0) -> dict[str, Any]:
    keys = Keys(prefix)
    with open_session(bus) as session:
        for sample in ask_until_answered(session, keys.table, timeout):
            try:
                table = json.loads(sample.payload.to_bytes())
            except ValueError as exc:
                raise BusError(f"the reply on {keys.table} is not JSON: {exc}") from None
            rows = table.get("rows") if isinstance(table, dict) else None
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise BusError(f"the reply on {keys.table} is not an association table")
            return table
    raise BusError(f"no coordinator answered on {keys.table} within {timeout:g} s")
