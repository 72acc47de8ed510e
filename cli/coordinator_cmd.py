"""`cornerfarm coordinator`: run a campaign until every cluster has its formation."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cornerfarm.cli import exitcodes
from cornerfarm.cli.busopts import add_endpoint_option, add_zenoh_config_option, coordinator_bus
from cornerfarm.coordinator.table import FORMATS, render

if TYPE_CHECKING:
    from cornerfarm.common.messages import SelectQuery


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "coordinator",
        help="run a campaign: hand out games, fold results",
        description="Run a campaign until every cluster has its "
        "formation; resumes from its database after a restart.",
    )
    p.add_argument("campaign", type=Path, help="campaign YAML file")
    p.add_argument("--db", type=Path, default=None, help="campaign database (default: store.path)")
    add_endpoint_option(p, "--listen", "listen on this endpoint as a router (default: bus.listen)")
    add_endpoint_option(p, "--connect", "join existing routers as a client instead of being one")
    add_zenoh_config_option(p)
    p.add_argument(
        "--serve",
        action="store_true",
        help="keep serving the table and the Selector after the campaign finished",
    )
    p.add_argument("--format", choices=FORMATS, default="text", help="format of the final table")
    p.set_defaults(func=cmd_coordinator)


def cmd_coordinator(args: argparse.Namespace) -> int:
    from cornerfarm.common.campaign.loader import load_campaign
    from cornerfarm.coordinator.service import run_coordinator

    campaign = load_campaign(args.campaign)
    bus = coordinator_bus(campaign, args.listen, args.connect, args.zenoh_config)
    db = args.db or campaign.store_path
    table = run_coordinator(campaign, db, bus, serve=args.serve, selector=_selector(Path(db)))
    print(render(table, args.format), end="")
    return exitcodes.OK


def _selector(db: Path) -> Callable[[SelectQuery], dict[str, Any]]:
    """The Selector the coordinator serves with --serve (`cornerfarm/select?team=NAME`, or a
    JSON `SelectQuery` payload with the defence seen), on its own database."""

    def answer(query: SelectQuery) -> dict[str, Any]:
        from cornerfarm.selector.data import select_query

        return select_query(db, query).to_dict()

    return answer
