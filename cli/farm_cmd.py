"""Farm subcommands: coordinator, worker, monitor, table, plot, demo."""

from __future__ import annotations

import argparse
import json
import logging
import os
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
from cornerfarm.common.bus import BusConfig, ask_until_answered, open_session
from cornerfarm.common.errors import BusError, CornerfarmError, InvalidInputError
from cornerfarm.common.keys import Keys
from cornerfarm.coordinator.table import FORMATS, PER_TEAM_COLUMNS, render

log = logging.getLogger(__name__)


def _add_bus_options(p: argparse.ArgumentParser, connect_required: bool) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        required=connect_required,
        help="router endpoint, e.g. tcp/10.0.0.5:7447 (repeatable)",
    )
    p.add_argument("--prefix", default="cornerfarm", help="key prefix of the farm")
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="a Zenoh JSON5 config file (TLS, user/password, ...)",
    )
    p.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="a raw Zenoh setting, VALUE in JSON5 (repeatable), e.g. "
        "transport/auth/usrpwd/user:'\"worker\"'",
    )
    p.add_argument(
        "--lease-ms",
        type=int,
        default=None,
        help="Zenoh link lease: a cut link is noticed after this long",
    )


def _overrides(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise InvalidInputError(f"--cfg takes KEY:VALUE, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _client_bus(args: argparse.Namespace) -> BusConfig:
    return BusConfig(
        mode="client",
        connect=tuple(args.connect or ()),
        lease_ms=args.lease_ms,
        config_file=args.zenoh_config,
        overrides=_overrides(args.cfg),
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "coordinator",
        help="run a campaign: hand out games, fold results",
        description="Run a campaign until every cluster has its "
        "formation; resumes from its database after a restart.",
    )
    p.add_argument("campaign", type=Path, help="campaign YAML file")
    p.add_argument("--db", type=Path, default=None, help="campaign database (default: store.path)")
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="listen on this endpoint as a router (default: bus.listen)",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="join existing routers as a client instead of being one",
    )
    p.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE")
    p.add_argument(
        "--serve",
        action="store_true",
        help="keep serving the table and the Selector after the campaign finished",
    )
    p.add_argument("--format", choices=FORMATS, default="text", help="format of the final table")
    p.set_defaults(func=cmd_coordinator)

    p = subparsers.add_parser(
        "worker",
        help="play games for a coordinator",
        description="Pull corner-kick-only games from a coordinator, "
        "play them in separate processes, deliver the results.",
    )
    _add_bus_options(p, connect_required=True)
    p.add_argument("--slots", default="1", help="concurrent games, a number or 'auto'")
    p.add_argument(
        "--backend",
        action="append",
        default=None,
        choices=("synthetic", "rcss"),
        help="game backend(s) this worker runs (default: synthetic)",
    )
    p.add_argument("--id", default=None, help="worker id (default: HOSTNAME-PID)")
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
        "(its programs and formation files)",
    )
    p.add_argument("--max-jobs", type=int, default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_worker)

    p = subparsers.add_parser(
        "monitor",
        help="watch a farm's progress topics",
        description="A live dashboard of the progress topics.",
    )
    _add_bus_options(p, connect_required=True)
    p.add_argument("--once", action="store_true", help="print the current state and exit")
    p.add_argument("--json", action="store_true", help="with --once: JSON for scripts")
    p.set_defaults(func=cmd_monitor)

    p = subparsers.add_parser("table", help="the association table (cluster -> formation)")
    _add_bus_options(p, connect_required=False)
    p.add_argument("--db", type=Path, default=None, help="read from a campaign database")
    p.add_argument("--format", choices=FORMATS, default="text")
    p.add_argument(
        "--per-team",
        action="store_true",
        help="teams whose own best formation differs from their cluster's",
    )
    p.add_argument("--out", type=Path, default=None, help="write to a file instead of stdout")
    p.set_defaults(func=cmd_table)

    p = subparsers.add_parser("plot", help="posterior densities per cluster, HDIs marked")
    p.add_argument("--db", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=cmd_plot)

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


# -- coordinator ----------------------------------------------------------------------
def coordinator_bus(
    campaign: Any,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    zenoh_config: Path | None = None,
) -> BusConfig:
    bus = campaign.bus
    mode = "client" if connect else bus.mode
    return BusConfig(
        mode=mode,
        listen=tuple(listen if listen is not None else (bus.listen if mode == "router" else ())),
        connect=tuple(connect if connect is not None else bus.connect),
        lease_ms=bus.lease_ms,
        config_file=zenoh_config or bus.zenoh_config,
        overrides=bus.zenoh,
    )


def cmd_coordinator(args: argparse.Namespace) -> int:
    from cornerfarm.common.campaign.loader import load_campaign
    from cornerfarm.coordinator.service import run_coordinator

    campaign = load_campaign(args.campaign)
    bus = coordinator_bus(campaign, args.listen, args.connect, args.zenoh_config)
    table = run_coordinator(campaign, args.db or campaign.store_path, bus, serve=args.serve)
    print(render(table, args.format), end="")
    return exitcodes.OK


# -- worker ---------------------------------------------------------------------------
def resolve_slots(value: str, backends: list[str]) -> int:
    if value == "auto":
        if "rcss" in backends:
            from cornerfarm.worker.rcss.slots import auto_slots

            return auto_slots()
        return os.cpu_count() or 1
    try:
        slots = int(value)
    except ValueError:
        raise InvalidInputError(f"--slots takes a number or 'auto', got {value!r}") from None
    if slots < 1:
        raise InvalidInputError(f"--slots must be at least 1, got {slots}")
    return slots


def cmd_worker(args: argparse.Namespace) -> int:
    from cornerfarm.worker.node import WorkerNode, WorkerOptions
    from cornerfarm.worker.preflight import preflight

    backends = args.backend or ["synthetic"]
    campaign = None
    if args.campaign is not None:
        from cornerfarm.common.campaign.loader import load_campaign

        campaign = load_campaign(args.campaign)
    preflight(backends, campaign)
    options = WorkerOptions(
        slots=resolve_slots(args.slots, backends),
        backends=tuple(backends),
        spool_path=args.spool,
        workdir=args.workdir,
        exit_when_done=args.exit_when_done,
        max_jobs=args.max_jobs,
    )
    if args.id:
        options.worker_id = args.id
    node = WorkerNode(_client_bus(args), args.prefix, options)
    node.install_signal_handlers()
    return node.run()


# -- monitor --------------------------------------------------------------------------
def snapshot(bus: BusConfig, prefix: str, timeout: float = 5.0) -> dict[str, Any]:
    """The progress topics as the coordinator answers them now."""
    keys = Keys(prefix)
    state: dict[str, Any] = {"summary": None, "clusters": {}, "workers": {}}
    with open_session(bus) as session:
        for sample in ask_until_answered(session, keys.progress_all, timeout):
            _file(state, str(sample.key_expr), json.loads(sample.payload.to_bytes()), keys)
    if state["summary"] is None:
        raise BusError(f"no coordinator answered on {keys.progress_all} within {timeout:g} s")
    return state


def _file(state: dict[str, Any], key: str, body: dict[str, Any], keys: Keys) -> None:
    """Put one progress sample where the dashboard looks for it."""
    if key == keys.progress_summary:
        state["summary"] = body
    elif key.startswith(f"{keys.prefix}/progress/cluster/"):
        state["clusters"][body.get("cluster", key.rsplit("/", 1)[-1])] = body
    elif key.startswith(f"{keys.prefix}/progress/worker-state/"):
        worker = body.get("worker", key.rsplit("/", 1)[-1])
        entry = state["workers"].setdefault(worker, {"worker": worker})
        entry.update({"state": body.get("state"), "spooled": body.get("spooled")})
    elif key.startswith(f"{keys.prefix}/progress/worker/"):
        worker = body.get("worker", key.rsplit("/", 1)[-1])
        state["workers"].setdefault(worker, {"worker": worker}).update(body)


def cmd_monitor(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    from cornerfarm.cli.dashboard import render as render_dashboard

    bus = _client_bus(args)
    if args.once:
        state = snapshot(bus, args.prefix)
        if args.json:
            print(json.dumps(state, indent=2))
        else:
            Console().print(render_dashboard(state["summary"], state["clusters"], state["workers"]))
        return exitcodes.OK
    keys = Keys(args.prefix)
    state = {"summary": None, "clusters": {}, "workers": {}}
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        body = json.loads(sample.payload.to_bytes())
        with lock:
            _file(state, str(sample.key_expr), body, keys)

    with open_session(bus) as session:
        session.declare_subscriber(keys.progress_all, on_sample)
        with Live(render_dashboard(None, {}, {}), refresh_per_second=2) as live:
            while True:
                time.sleep(0.5)
                with lock:
                    live.update(
                        render_dashboard(
                            state["summary"], dict(state["clusters"]), dict(state["workers"])
                        )
                    )


# -- table and plot -------------------------------------------------------------------
def cmd_table(args: argparse.Namespace) -> int:
    from cornerfarm.coordinator.store import Store
    from cornerfarm.coordinator.table import association_table, per_team_table

    if args.db is None and not args.connect:
        raise InvalidInputError("table needs --db PATH or --connect ENDPOINT")
    if args.db is not None:
        store = Store.read_only(args.db)
        try:
            mass = json.loads(store.meta("mass") or "0.95")
            table = per_team_table(store, mass) if args.per_team else association_table(store, mass)
        finally:
            store.close()
    else:
        if args.per_team:
            raise InvalidInputError("--per-team reads the ledger: use --db PATH")
        table = fetch_table(_client_bus(args), args.prefix)
    text = (
        render(table, args.format, PER_TEAM_COLUMNS)
        if args.per_team
        else render(table, args.format)
    )
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")
    return exitcodes.OK if table["rows"] or args.per_team else exitcodes.NOT_FOUND


def fetch_table(bus: BusConfig, prefix: str, timeout: float = 5.0) -> dict[str, Any]:
    keys = Keys(prefix)
    with open_session(bus) as session:
        for sample in ask_until_answered(session, keys.table, timeout):
            return json.loads(sample.payload.to_bytes())
    raise BusError(f"no coordinator answered on {keys.table} within {timeout:g} s")


def cmd_plot(args: argparse.Namespace) -> int:
    from cornerfarm.coordinator.plots.posteriors import plot_posteriors
    from cornerfarm.coordinator.store import Store

    store = Store.read_only(args.db)
    try:
        for path in plot_posteriors(store, args.out, json.loads(store.meta("mass") or "0.95")):
            print(path)
    finally:
        store.close()
    return exitcodes.OK


# -- demo -----------------------------------------------------------------------------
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
        _file(state, key, body, node.keys)
    return state["summary"], state["clusters"], state["workers"]


__all__ = ["CornerfarmError", "register"]
