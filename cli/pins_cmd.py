"""`cornerfarm pins`: what this machine's games of a campaign would be played with."""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from cornerfarm.cli import exitcodes


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "pins",
        help="print what this machine plays a campaign's games with, to pin it",
        description="Print the `pins:` section of a campaign as this machine would play its "
        "games: the server's version line and the SHA-256 of each team's programs and "
        "formation files, by content. Run it on the machine whose install is the "
        "reference, and paste the output into the campaign file: every result played "
        "with anything else is then refused, and its worker stops (exit 7).",
    )
    p.add_argument("campaign", type=Path, help="campaign YAML file")
    p.set_defaults(func=cmd_pins)


def cmd_pins(args: argparse.Namespace) -> int:
    from cornerfarm.common.campaign.jobs import probe_jobs
    from cornerfarm.common.campaign.loader import load_campaign
    from cornerfarm.worker.backends import load_backend
    from cornerfarm.worker.preflight import preflight

    campaign = load_campaign(args.campaign)
    preflight([campaign.backend], campaign)  # names what this machine lacks, first
    backend = load_backend(campaign.backend)
    pinned: dict[str, str] = {}
    for job in probe_jobs(campaign):
        pinned.update(backend.pins(job))
    print(f"# what this machine plays campaign {campaign.name!r} with (cornerfarm pins)")
    print(yaml.safe_dump({"pins": dict(sorted(pinned.items()))}, sort_keys=False), end="")
    return exitcodes.OK
