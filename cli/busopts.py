"""The bus options the subcommands share: where to connect, Zenoh settings, the prefix."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cornerfarm.cli import argtypes
from cornerfarm.common.bus import BusConfig
from cornerfarm.common.campaign.model import BusMode

if TYPE_CHECKING:
    from cornerfarm.common.campaign.model import Campaign


def add_endpoint_option(
    p: argparse.ArgumentParser, flag: str, help: str, required: bool = False
) -> None:
    """A repeatable Zenoh endpoint option (`--connect`, `--listen`), checked as it is read."""
    p.add_argument(
        flag,
        action="append",
        default=None,
        type=argtypes.endpoint,
        metavar="ENDPOINT",
        required=required,
        help=help,
    )


def add_zenoh_config_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="a Zenoh JSON5 config file (TLS, user/password, ...)",
    )


def add_bus_options(p: argparse.ArgumentParser, connect_required: bool) -> None:
    add_endpoint_option(
        p, "--connect", "router endpoint, e.g. tcp/10.0.0.5:7447 (repeatable)", connect_required
    )
    p.add_argument("--prefix", default="cornerfarm", help="key prefix of the farm")
    add_zenoh_config_option(p)
    p.add_argument(
        "--cfg",
        action="append",
        default=[],
        type=argtypes.key_value,
        metavar="KEY:VALUE",
        help="a raw Zenoh setting, VALUE in JSON5 (repeatable), e.g. "
        "transport/auth/usrpwd/user:'\"worker\"'",
    )
    p.add_argument(
        "--lease-ms",
        type=argtypes.positive_int,
        default=None,
        help="Zenoh link lease: a cut link is noticed after this long",
    )


def overrides(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, _, value = argtypes.key_value(pair).partition(":")  # the rule `--cfg` was parsed with
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def client_bus(args: argparse.Namespace) -> BusConfig:
    return BusConfig(
        mode=BusMode.CLIENT,
        connect=tuple(args.connect or ()),
        lease_ms=args.lease_ms,
        config_file=args.zenoh_config,
        overrides=overrides(args.cfg),
    )


def coordinator_bus(
    campaign: Campaign,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    zenoh_config: Path | None = None,
) -> BusConfig:
    bus = campaign.bus
    mode = BusMode.CLIENT if connect else bus.mode
    return BusConfig(
        mode=mode,
        listen=tuple(
            listen if listen is not None else (bus.listen if mode == BusMode.ROUTER else ())
        ),
        connect=tuple(connect if connect is not None else bus.connect),
        lease_ms=bus.lease_ms,
        config_file=zenoh_config or bus.zenoh_config,
        overrides=bus.zenoh,
    )
