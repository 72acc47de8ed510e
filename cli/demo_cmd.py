"""`cornerfarm demo`: a whole farm on this machine, on the paper's campaign."""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from cornerfarm.cli import exitcodes
from cornerfarm.cli.watch_cmd import file_progress
from cornerfarm.common.bus import BusConfig
from cornerfarm.common.errors import InvalidInputError
from cornerfarm.coordinator.table import render


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="a whole farm on this machine (synthetic games)",
        description="Start a coordinator on loopback and local workers "
        "on the paper's campaign, show live progress, print the table.",
    )
    p.add_argument("--workers", type=int, default=4)
    p.add_argument(
        "--campaign",
        type=Path,
        default=None,
        help="campaign file (default: the shipped examples/paper.yaml)",
    )
    p.add_argument(
        "--db",
        type=Path,
        default=Path("cornerfarm-demo.db"),
        help="the demo's database, replaced at each run",
    )
    p.add_argument("--plot", type=Path, default=None, help="also write posterior plots here")
    p.add_argument("--quiet", action="store_true", help="no live dashboard")
    p.set_defaults(func=cmd_demo)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cmd_demo(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    from cornerfarm.cli.dashboard import render as render_dashboard
    from cornerfarm.common.campaign.loader import example_path, load_campaign
    from cornerfarm.coordinator import progress
    from cornerfarm.coordinator.node import CoordinatorNode, CoordinatorOptions
    from cornerfarm.coordinator.service import open_store

    if args.workers < 1:
        raise InvalidInputError(f"--workers must be at least 1, got {args.workers}")
    campaign = load_campaign(args.campaign or example_path("paper.yaml"))
    for suffix in ("", "-wal", "-shm"):
        Path(f"{args.db}{suffix}").unlink(missing_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    store = open_store(campaign, args.db)
    node = CoordinatorNode(
        campaign, store, BusConfig(mode="router", listen=(endpoint,)), CoordinatorOptions()
    )
    errors: list[BaseException] = []

    def serve() -> None:
        try:
            node.run()
        except BaseException as exc:  # reported below, in the main thread
            errors.append(exc)
            node.ready.set()

    thread = threading.Thread(target=serve, name="coordinator", daemon=True)
    started = time.monotonic()
    thread.start()
    node.ready.wait(30)
    if errors:
        raise errors[0]
    scratch = Path(tempfile.mkdtemp(prefix="cornerfarm-demo-"))
    workers = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cornerfarm.cli.main",
                "worker",
                "--connect",
                endpoint,
                "--prefix",
                campaign.bus.prefix,
                "--id",
                f"demo-w{i}",
                "--exit-when-done",
                "--spool",
                str(scratch / f"spool-{i}.db"),
                "--workdir",
                str(scratch / f"games-{i}"),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for i in range(args.workers)
    ]
    console = Console(stderr=True)
    try:
        if args.quiet:
            thread.join()
        else:
            with Live(console=console, refresh_per_second=4) as live:
                while thread.is_alive():
                    thread.join(0.25)
                    items = _demo_state(node)
                    live.update(render_dashboard(*items))
        for w in workers:
            w.wait(timeout=30)
    finally:
        for w in workers:
            if w.poll() is None:
                w.terminate()
        shutil.rmtree(scratch, ignore_errors=True)
    if errors:
        raise errors[0]
    elapsed = time.monotonic() - started
    from cornerfarm.coordinator.table import association_table

    table = association_table(store, campaign.decision.mass)
    print(render(table, "text"), end="")
    print(
        f"\n{progress.summary(node.engine, time.time(), 0)['games_done']} games in {elapsed:.1f} s "
        f"with {args.workers} workers; database: {args.db}"
    )
    if args.plot:
        from cornerfarm.coordinator.plots.posteriors import plot_posteriors

        for path in plot_posteriors(store, args.plot, campaign.decision.mass):
            print(path)
    store.close()
    return exitcodes.OK


def _demo_state(node: Any) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The dashboard's data, read from the coordinator's last published snapshot."""
    snapshot_items = getattr(node, "last_progress", None)
    if not snapshot_items:
        return None, {}, {}
    state: dict[str, Any] = {"summary": None, "clusters": {}, "workers": {}}
    for key, body in snapshot_items:
        file_progress(state, key, body, node.keys)
    return state["summary"], state["clusters"], state["workers"]
