"""`cornerfarm plot`: posterior densities per cluster, HDIs marked."""

from __future__ import annotations

import argparse
from pathlib import Path

from cornerfarm.cli import exitcodes
from cornerfarm.cli.paths import plot_directory


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "plot",
        help="posterior densities per cluster, HDIs marked",
        description="Draw each cluster's posterior densities (one curve per formation, its "
        "HDI shaded) from a campaign database, finished or still running, as PNGs.",
    )
    p.add_argument("--db", type=Path, required=True, help="the campaign database to read")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from cornerfarm.cli.figures import posterior_plots
    from cornerfarm.coordinator.store import Store

    out = plot_directory(args.out, "--out")
    store = Store.read_only(args.db)
    try:
        for path in posterior_plots(store, out):
            print(path)
    finally:
        store.close()
    return exitcodes.OK
