"""`cornerfarm worker`: play a coordinator's games on this machine."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from cornerfarm.cli import argtypes, exitcodes
from cornerfarm.cli.busopts import add_bus_options, client_bus
from cornerfarm.common.campaign.model import Backend

if TYPE_CHECKING:
    from cornerfarm.common.campaign.model import Campaign


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "worker",
        help="play games for a coordinator",
        description="Pull corner-kick-only games from a coordinator, "
        "play them in separate processes, deliver the results.",
    )
    add_bus_options(p, connect_required=True)
    p.add_argument(
        "--slots", default="1", type=argtypes.slots, help="concurrent games, a number or 'auto'"
    )
    p.add_argument(
        "--backend",
        action="append",
        default=None,
        choices=[str(b) for b in Backend],
        help="game backend(s) this worker runs (default: synthetic)",
    )
    p.add_argument(
        "--id", default=None, type=argtypes.worker_id, help="worker id (default: HOSTNAME-PID)"
    )
    p.add_argument("--spool", type=Path, default=None, help="result spool file (SQLite)")
    p.add_argument("--workdir", type=Path, default=None, help="scratch directory for games")
    p.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit once the coordinator says its campaign is finished",
    )
    p.add_argument(
        "--campaign",
        type=Path,
        default=None,
        help="check at start-up that this machine can run every game of this campaign "
        "(its programs and formation files), and play only that campaign's games",
    )
    p.add_argument("--max-jobs", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_worker)


def resolve_slots(value: str, backends: list[Backend], campaign: Campaign | None = None) -> int:
    """`--slots`: a count, or `auto`: the fewest any of the worker's backends asks for."""
    if value == "auto":
        from cornerfarm.worker.backends import load_backend

        return min(load_backend(backend).auto_slots(campaign) for backend in backends)
    return argtypes.positive_int(value)  # the rule `--slots` was parsed with


def cmd_worker(args: argparse.Namespace) -> int:
    from cornerfarm.worker.node import WorkerNode, WorkerOptions
    from cornerfarm.worker.preflight import preflight

    backends = [Backend(name) for name in args.backend or [Backend.SYNTHETIC]]
    campaign = None
    if args.campaign is not None:
        from cornerfarm.common.campaign.loader import load_campaign

        campaign = load_campaign(args.campaign)
    preflight(backends, campaign)
    options = WorkerOptions(
        slots=resolve_slots(args.slots, backends, campaign),
        backends=tuple(backends),
        spool_path=args.spool,
        workdir=args.workdir,
        exit_when_done=args.exit_when_done,
        max_jobs=args.max_jobs,
        campaign=campaign,
    )
    if args.id:
        options.worker_id = args.id
    node = WorkerNode(client_bus(args), args.prefix, options)
    node.install_signal_handlers()
    code = node.run()
    return exitcodes.REFUSED if node.shut_out is not None else code
