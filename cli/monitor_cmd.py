"""`cornerfarm monitor`: watch a farm's progress topics (terminal or web)."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

from cornerfarm.cli import exitcodes
from cornerfarm.cli.busopts import add_bus_options, client_bus
from cornerfarm.cli.progress_state import empty_state, file_progress, forget_quiet, progress_body
from cornerfarm.common.bus import BusConfig, ask_until_answered, open_session
from cornerfarm.common.errors import BusError
from cornerfarm.common.keys import Keys


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "monitor",
        help="watch a farm's progress topics",
        description="A live dashboard of the progress topics.",
    )
    add_bus_options(p, connect_required=True)
    p.add_argument("--once", action="store_true", help="print the current state and exit")
    p.add_argument("--json", action="store_true", help="with --once: JSON for scripts")
    p.add_argument(
        "--web", action="store_true", help="serve a live dashboard page for a browser instead"
    )
    p.add_argument("--port", type=int, default=8080, help="with --web: the page's port (8080)")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="with --web: the address to serve on (0.0.0.0: every machine of the lab)",
    )
    p.set_defaults(func=cmd_monitor)


def snapshot(bus: BusConfig, prefix: str, timeout: float = 5.0) -> dict[str, Any]:
    """The progress topics as the coordinator answers them now."""
    keys = Keys(prefix)
    state = empty_state()
    with open_session(bus) as session:
        for sample in ask_until_answered(session, keys.progress_all, timeout):
            key = str(sample.key_expr)
            body = progress_body(key, sample.payload.to_bytes())
            if body is not None:
                file_progress(state, key, body, keys)
    if state["summary"] is None:
        raise BusError(f"no coordinator answered on {keys.progress_all} within {timeout:g} s")
    return state


def cmd_monitor(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    from cornerfarm.cli.dashboard import render as render_dashboard

    bus = client_bus(args)
    if args.web:
        from cornerfarm.cli.web import serve

        if not 0 < args.port < 65536:
            print(f"cornerfarm monitor: --port must be 1..65535, got {args.port}", file=sys.stderr)
            return exitcodes.USAGE
        serve(bus, args.prefix, args.host, args.port, threading.Event())
        return exitcodes.OK
    if args.once:
        state = snapshot(bus, args.prefix)
        if args.json:
            print(json.dumps(state, indent=2))
        else:
            Console().print(render_dashboard(state["summary"], state["clusters"], state["workers"]))
        return exitcodes.OK
    keys = Keys(args.prefix)
    state = empty_state()
    seen: dict[str, float] = {}
    heard: list[float | None] = [None]
    """When the last summary arrived: past a second or two, the coordinator is silent."""
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:  # on Zenoh's thread: nothing may escape
        key = str(sample.key_expr)
        body = progress_body(key, sample.payload.to_bytes())
        if body is not None:
            with lock:
                filed = file_progress(state, key, body, keys, seen, time.monotonic())
                if filed and key == keys.progress_summary:
                    heard[0] = time.monotonic()

    with open_session(bus) as session:
        session.declare_subscriber(keys.progress_all, on_sample)
        with Live(render_dashboard(None, {}, {}), refresh_per_second=2) as live:
            while True:
                time.sleep(0.5)
                with lock:
                    forget_quiet(state, seen, time.monotonic())
                    last = heard[0]
                    live.update(
                        render_dashboard(
                            state["summary"],
                            dict(state["clusters"]),
                            dict(state["workers"]),
                            (live.console.size.width, live.console.size.height),
                            None if last is None else time.monotonic() - last,
                        )
                    )
                    finished = bool((state["summary"] or {}).get("finished"))
                if finished:
                    break
    print("cornerfarm monitor: the campaign is finished", file=sys.stderr)
    return exitcodes.OK
