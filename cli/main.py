"""Entry point of the `cornerfarm` command: builds the parser from each subcommand module."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from cornerfarm.cli import exitcodes
from cornerfarm.common import __version__
from cornerfarm.common.errors import (
    BusError,
    ConfigError,
    CornerfarmError,
    Interrupted,
    SelectionError,
    StoreError,
    UsageError,
)

COMMANDS = (
    "validate",
    "coordinator",
    "worker",
    "monitor",
    "table",
    "plot",
    "demo",
    "cluster",
    "select",
    "exclude-worker",
    "pins",
    "acl",
)
"""The subcommands, in the order `--help` lists them."""
MODULE_OF = {command: f"cornerfarm.cli.{command.replace('-', '_')}_cmd" for command in COMMANDS}
"""Each subcommand's module (`cli/COMMAND_cmd.py`, with its `register(subparsers)`): a
worker starting up imports only its own (no scipy)."""
SUBCOMMAND_MODULES = tuple(MODULE_OF.values())


def _modules_for(argv: Sequence[str]) -> tuple[str, ...]:
    command = next((a for a in argv if not a.startswith("-")), None)
    return (MODULE_OF[command],) if command in MODULE_OF else SUBCOMMAND_MODULES


def build_parser(modules: Sequence[str] = SUBCOMMAND_MODULES) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cornerfarm",
        description="Find by simulation which corner-kick formation (or free-kick, "
        "kick-in formation) works best against which kind of opponent.",
    )
    parser.add_argument("--version", action="version", version=f"cornerfarm {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-v: debug)"
    )
    parser.add_argument(
        "-q",
        "--quiet",
        dest="less_log",
        action="count",
        default=0,
        help="less log output (warnings only)",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(subparsers)
    for name in LONG_RUNNING & subparsers.choices.keys():  # also after the command's name
        command = subparsers.choices[name]
        command.add_argument(
            "-v", "--verbose", dest="more_here", action="count", default=0, help="debug log"
        )
        command.add_argument(
            "-q", "--quiet", dest="less_here", action="count", default=0, help="warnings only"
        )
    return parser


LONG_RUNNING = frozenset({"coordinator", "worker"})
"""Commands that log what they do at INFO by default (the others: warnings only)."""


def log_level(args: argparse.Namespace) -> int:
    """INFO for a long-running command (or `select --live`), else WARNING; each -v one
    step more, each -q one step less."""
    live = getattr(args, "live", None) is not None
    base = logging.INFO if args.command in LONG_RUNNING or live else logging.WARNING
    more = args.verbose + getattr(args, "more_here", 0)  # -v before the command and after it
    less = args.less_log + getattr(args, "less_here", 0)
    return max(logging.DEBUG, min(logging.ERROR, base - 10 * more + 10 * less))


EXIT_CODE_OF: tuple[tuple[type[CornerfarmError], int], ...] = (
    (BusError, exitcodes.CONNECT),
    (SelectionError, exitcodes.NOT_FOUND),
    (StoreError, exitcodes.STORE),
    (Interrupted, exitcodes.INTERRUPTED),
    (UsageError, exitcodes.USAGE),
    (CornerfarmError, exitcodes.FAILURE),
)
"""Each error kind's exit code, the first that matches (docs/farm.md#exit-codes)."""


def os_problem(exc: OSError) -> str:
    """One line for a file the command could not use: what, which, why."""
    where = f" {exc.filename}" if exc.filename else ""
    return f"cannot use{where}: {exc.strerror or exc}"


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_modules_for(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=log_level(args), format="%(asctime)s %(levelname)s %(message)s")
    try:
        code = int(args.func(args) or exitcodes.OK)
        sys.stdout.flush()  # here, so that a closed pipe is met inside the try
        return code
    except ConfigError as exc:
        for problem in exc.problems:
            print(f"cornerfarm: {problem}", file=sys.stderr)
        return exitcodes.CONFIG
    except CornerfarmError as exc:
        print(f"cornerfarm: {exc}", file=sys.stderr)
        return next(code for kind, code in EXIT_CODE_OF if isinstance(exc, kind))
    except KeyboardInterrupt:
        print("cornerfarm: interrupted", file=sys.stderr)
        return exitcodes.INTERRUPTED
    except BrokenPipeError:  # `... | head` read what it wanted: no traceback, no noise
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return exitcodes.OK
    except OSError as exc:  # a path that cannot be read or written, a permission
        print(f"cornerfarm: {os_problem(exc)}", file=sys.stderr)
        return exitcodes.FAILURE


if __name__ == "__main__":
    sys.exit(main())
