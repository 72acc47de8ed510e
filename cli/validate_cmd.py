"""`cornerfarm validate`: the paper's system validation of the decision engine."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from cornerfarm.cli import argtypes, exitcodes
from cornerfarm.cli.paths import replaceable
from cornerfarm.common.errors import CornerfarmError, InvalidInputError, UsageError
from cornerfarm.common.stats.policy import (
    ALLOCATIONS,
    CHECK_ORDERS,
    RULES,
    THRESHOLDS,
    TIE_BREAKS,
    UNITS,
    DecisionPolicy,
)
from cornerfarm.common.stats.validation import ValidationSettings, format_table, run_validation


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="check how well the decision engine orders known success rates",
        description="The paper's system validation: pairs of known success rates whose "
        "difference falls in 0.01-wide bins, n samples per formation per step, the "
        "decision engine deciding. Prints a table per bin; optionally JSON and a figure.",
    )
    defaults = ValidationSettings()
    parser.add_argument(
        "--n", type=argtypes.positive_int, default=defaults.n, help="samples per step (20)"
    )
    parser.add_argument(
        "--max-steps",
        type=argtypes.positive_int,
        default=defaults.max_steps,
        help="steps before a pair counts as undecided (50)",
    )
    parser.add_argument(
        "--pairs-per-bin",
        type=argtypes.positive_int,
        default=defaults.pairs_per_bin,
        help="pairs per 0.01-wide bin (10)",
    )
    parser.add_argument(
        "--bins", type=argtypes.positive_int, default=defaults.bins, help="bins (10)"
    )
    parser.add_argument("--rule", choices=RULES, default=defaults.rule, help="paper, glr or odds")
    parser.add_argument(
        "--allocation",
        choices=ALLOCATIONS,
        default=defaults.allocation,
        help="blocks (n per formation per step), top-two or balanced (2n shared)",
    )
    parser.add_argument(
        "--check-order",
        choices=CHECK_ORDERS,
        default="rope-first",
        help="paper rule: check the ROPE before the sign, or after",
    )
    parser.add_argument(
        "--hdi-shortcut",
        action="store_true",
        help="paper rule: difference from the two HDIs, as in the paper",
    )
    parser.add_argument(
        "--delta",
        type=argtypes.open_fraction,
        default=DecisionPolicy().delta,
        help="glr and odds rules: error probability (0.05)",
    )
    parser.add_argument(
        "--threshold",
        choices=THRESHOLDS,
        default="proven",
        help="glr rule: the proven threshold, or the heuristic one (no proof)",
    )
    parser.add_argument(
        "--tie-break",
        choices=TIE_BREAKS,
        default="variance",
        help="at 'equal': the smaller posterior variance (the paper's) or the higher mean",
    )
    parser.add_argument(
        "--unit",
        choices=UNITS,
        default="kick",
        help="odds rule: its evidence per corner kick, or per game (with --games)",
    )
    parser.add_argument(
        "--games",
        type=int,
        default=0,
        metavar="KICKS",
        help="play games of KICKS corner kicks (e.g. 37): n is then games per step",
    )
    parser.add_argument(
        "--opponents",
        type=argtypes.positive_int,
        default=1,
        help="clusters of this many opponents, met in turn (with --games)",
    )
    parser.add_argument(
        "--spread",
        type=float,
        default=defaults.spread,
        help="with --opponents: each opponent's offset to the rates, uniform in +-spread (0.2)",
    )
    parser.add_argument(
        "--dispersion",
        type=float,
        default=1.0,
        help="games whose successes vary this many times the binomial variance (with --games)",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="random seed (0)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results as JSON")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="write the figure")
    parser.add_argument(
        "--force", action="store_true", help="replace --json/--plot files it did not write"
    )
    parser.set_defaults(func=run)


def _a_report(path: Path) -> bool:
    """Whether `path` holds a report that `cornerfarm validate --json` wrote."""
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(body, dict) and {"settings", "bins"} <= set(body)


def _an_image(path: Path) -> bool:
    """Whether `path` is a PNG image (a figure; written again, it is replaced)."""
    try:
        with path.open("rb") as f:
            return f.read(8) == b"\x89PNG\r\n\x1a\n"
    except OSError:
        return False


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse, before the run, an output that cannot be written or would replace a file
    this command did not write."""
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise UsageError(f"--plot {args.plot}: the figure is a PNG; give a path ending .png")
    for option, path, ours in (("--json", args.json, _a_report), ("--plot", args.plot, _an_image)):
        if path is None:
            continue
        if path.is_dir():
            raise UsageError(f"{option} {path} is a directory; give a file path")
        if not path.parent.is_dir():
            raise InvalidInputError(f"{option} {path}: no directory {path.parent}")
        replaceable(path, ours, args.force, option)


def run(args: argparse.Namespace) -> int:
    _check_outputs(args)
    try:  # every setting comes from an option: a value out of range is a usage error
        policy = DecisionPolicy(
            check_order=args.check_order,
            hdi_shortcut=args.hdi_shortcut,
            delta=args.delta,
            threshold=args.threshold,
            tie_break=args.tie_break,
            **({"rule": args.rule, "unit": args.unit} if args.unit != "kick" else {}),
        )
        settings = ValidationSettings(
            n=args.n,
            max_steps=args.max_steps,
            pairs_per_bin=args.pairs_per_bin,
            bins=args.bins,
            rule=args.rule,
            allocation=args.allocation,
            seed=args.seed,
            games=args.games,
            opponents=args.opponents,
            spread=args.spread,
            dispersion=args.dispersion,
            policy=policy,
        )
    except InvalidInputError as exc:
        raise UsageError(str(exc)) from None
    console = Console(stderr=True)
    columns = (
        TextColumn("validating"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("steps"),
        TimeElapsedColumn(),
    )
    with Progress(
        *columns, console=console, transient=True, disable=not console.is_terminal
    ) as bar:
        task = bar.add_task("validate", total=settings.max_steps)
        started = time.perf_counter()
        report = run_validation(settings, lambda done, _: bar.update(task, completed=done))
        seconds = time.perf_counter() - started
    print(format_table(report))
    print(f"{int(report.pair_bin.size)} pairs in {seconds:.1f} s")
    try:
        if args.json:
            body = {**report.to_json(), "seconds": round(seconds, 3)}
            args.json.write_text(json.dumps(body, indent=2) + "\n")
            print(f"wrote {args.json}", file=sys.stderr)
        if args.plot:
            from cornerfarm.cli.figures import save
            from cornerfarm.common.stats.figures import validation_figure

            save(validation_figure(report), args.plot)
            print(f"wrote {args.plot}", file=sys.stderr)
    except OSError as exc:
        raise CornerfarmError(f"cannot write {exc.filename}: {exc.strerror}") from exc
    return exitcodes.OK
