"""`cornerfarm demo`: a whole farm on this machine, on the paper's campaign."""

from __future__ import annotations

import argparse
import contextlib
import shutil
import signal
import sqlite3
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from cornerfarm.cli import argtypes, exitcodes
from cornerfarm.cli.local_farm import cornerfarm_command, free_port, worker_args
from cornerfarm.cli.paths import plot_directory, replaceable
from cornerfarm.cli.progress_state import file_progress
from cornerfarm.common.bus import BusConfig
from cornerfarm.common.campaign.model import BusMode
from cornerfarm.common.errors import StoreError
from cornerfarm.coordinator.table import render

WORKER_GRACE_S = 10.0
"""How long the finished demo waits for its workers to leave before stopping them."""
STOP_GRACE_S = 3.0
"""How long stopped workers may take to exit before they are killed."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="a whole farm on this machine (synthetic games)",
        description="Start a coordinator on loopback and local workers "
        "on the paper's campaign, show live progress, print the table.",
    )
    p.add_argument(
        "--workers", type=argtypes.positive_int, default=4, help="local workers to start (4)"
    )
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
        help="the demo's database, replaced at each run (another campaign's, or a "
        "coordinator's, only with --force)",
    )
    p.add_argument("--force", action="store_true", help="replace --db whatever it holds")
    p.add_argument("--plot", type=Path, default=None, help="also write posterior plots here")
    p.add_argument("--quiet", action="store_true", help="no live dashboard")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    from cornerfarm.cli.dashboard import render as render_dashboard
    from cornerfarm.common.campaign.loader import example_path, load_campaign
    from cornerfarm.coordinator import progress
    from cornerfarm.coordinator.node import CoordinatorNode, CoordinatorOptions
    from cornerfarm.coordinator.service import open_store

    campaign = load_campaign(args.campaign or example_path("paper.yaml"))
    if args.plot is not None:
        plot_directory(args.plot, "--plot")
    replaceable(args.db, lambda path: _demo_of(path) == campaign.name, args.force, "--db")
    for suffix in ("", "-wal", "-shm"):
        Path(f"{args.db}{suffix}").unlink(missing_ok=True)
    signal.signal(signal.SIGTERM, _interrupt)  # so that the cleanup below runs
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    store = open_store(campaign, args.db, demo=True)  # marked: the next demo may replace it
    node = CoordinatorNode(
        campaign, store, BusConfig(mode=BusMode.ROUTER, listen=(endpoint,)), CoordinatorOptions()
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
            cornerfarm_command(
                *worker_args(
                    endpoint,
                    f"demo-w{i}",
                    scratch,
                    "--prefix",
                    campaign.bus.prefix,
                    "--exit-when-done",
                )
            ),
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
                    size = (console.size.width, console.size.height)
                    live.update(render_dashboard(*items, size))
        deadline = time.monotonic() + WORKER_GRACE_S
        for w in workers:  # a worker that never met the coordinator before it ended waits
            with contextlib.suppress(subprocess.TimeoutExpired):
                w.wait(timeout=max(deadline - time.monotonic(), 0.1))
    finally:
        node.stop()
        for w in workers:
            if w.poll() is None:
                w.terminate()
        deadline = time.monotonic() + STOP_GRACE_S  # their spools go with the scratch dir
        for w in workers:
            try:
                w.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                w.kill()
                w.wait()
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
        from cornerfarm.cli.figures import posterior_plots

        for path in posterior_plots(store, args.plot):
            print(path)
    store.close()
    return exitcodes.OK


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _demo_of(path: Path) -> str | None:
    """The campaign of a database that `cornerfarm demo` wrote (None for any other)."""
    from cornerfarm.coordinator.service import DEMO, WRITTEN_BY
    from cornerfarm.coordinator.store import Store

    try:
        store = Store.read_only(path)
    except StoreError:
        return None
    try:
        return store.meta("campaign") if store.meta(WRITTEN_BY) == DEMO else None
    except sqlite3.DatabaseError:
        return None
    finally:
        store.close()


def _demo_state(node: Any) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The dashboard's data, read from the coordinator's last published snapshot."""
    snapshot_items = node.outbound.last_progress
    if not snapshot_items:
        return None, {}, {}
    state: dict[str, Any] = {"summary": None, "clusters": {}, "workers": {}}
    for key, body in snapshot_items:
        file_progress(state, key, body, node.keys)
    return state["summary"], state["clusters"], state["workers"]
