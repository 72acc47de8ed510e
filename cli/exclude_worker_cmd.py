"""`cornerfarm exclude-worker`: take one worker's folded results out of the posteriors."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cornerfarm.cli import exitcodes
from cornerfarm.common.errors import SelectionError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "exclude-worker",
        help="take a worker's results out of a campaign (an odd or broken machine)",
        description="Take every folded result of one worker out of the posteriors: they "
        "stay in the ledger, marked excluded; the decisions and associations of the "
        "clusters they were in are forgotten, and the coordinator decides those again "
        "from what is left when it resumes. The worker gets no more games of the "
        "campaign. Run it with the coordinator stopped.",
    )
    p.add_argument("worker", help="the worker's id (as the table and the monitor show it)")
    p.add_argument("--db", type=Path, required=True, help="the campaign database")
    p.add_argument("--reason", default="excluded by hand", help="why, kept with the exclusion")
    p.set_defaults(func=cmd_exclude_worker)


def cmd_exclude_worker(args: argparse.Namespace) -> int:
    from cornerfarm.coordinator.dblock import sole_writer
    from cornerfarm.coordinator.store import Store

    store = Store.for_maintenance(args.db)
    try:
        with sole_writer(args.db, "excluding a worker"):
            workers = store.workers_with_results()
            if args.worker not in workers:
                raise SelectionError(
                    f"no result of worker {args.worker!r} in {args.db}; workers with results: "
                    f"{', '.join(workers) or 'none'}"
                )
            with store.transaction():
                games, clusters, pins = store.exclude_worker(args.worker, args.reason, time.time())
    finally:
        store.close()
    if games == 0:
        print(f"worker {args.worker}: its results were excluded already", file=sys.stderr)
        return exitcodes.OK
    print(
        f"worker {args.worker}: {games} results out of the posteriors (kept in the ledger, "
        f"marked excluded); clusters decided again: {', '.join(clusters)}; "
        f"{pins} pins it had set forgotten. Start the coordinator again to go on.",
        file=sys.stderr,
    )
    return exitcodes.OK
