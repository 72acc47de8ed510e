"""`cornerfarm monitor --web`: the progress topics as one live page in a browser.

The standard library's threading HTTP server serves three paths:
- `/`: the page (`dashboard.html`, no external files: it draws the posterior densities
  itself from the Beta parameters the cluster topics carry);
- `/state`: the progress as JSON, as `monitor --once --json` prints it;
- `/events`: Server-Sent Events, one message per progress sample, so the page updates
  without reloading.
The bus side is a subscriber on the progress topics, plus one query at start so that
the page has everything at once.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

import zenoh

from cornerfarm.cli.progress_state import empty_state, file_progress, forget_quiet, progress_body
from cornerfarm.common.bus import BusConfig, ask_until_answered, open_session
from cornerfarm.common.errors import UsageError
from cornerfarm.common.keys import Keys

log = logging.getLogger(__name__)

HEARTBEAT_S = 15.0
"""A comment line this often keeps idle event streams (and proxies) open."""
MAX_BACKLOG = 1000
"""Updates kept for slow pages; one further behind starts again from the whole state."""


class LiveProgress:
    """The latest progress, and the updates since, for any number of pages (thread-safe)."""

    def __init__(self, keys: Keys) -> None:
        self.keys = keys
        self.state: dict[str, Any] = empty_state()
        self.seen: dict[str, float] = {}
        """When the coordinator last published each worker (monotonic seconds)."""
        self.updates: list[dict[str, Any]] = []
        self.first = 0
        """Number of the first update still in `updates`."""
        self.changed = threading.Condition()

    def on_sample(self, key: str, body: dict[str, Any], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self.changed:
            gone = forget_quiet(self.state, self.seen, now)
            if gone:  # the pages forget them too
                self._add({"gone": gone})
            if not file_progress(self.state, key, body, self.keys, self.seen, now):
                return
            update = empty_state()
            file_progress(update, key, body, self.keys)
            if update["workers"]:  # a worker's two topics: send its merged record
                name = next(iter(update["workers"]))
                update["workers"] = {name: self.state["workers"][name]}
            self._add({k: v for k, v in update.items() if v})

    def _add(self, update: dict[str, Any]) -> None:
        self.updates.append(update)
        if len(self.updates) > MAX_BACKLOG:
            drop = len(self.updates) - MAX_BACKLOG
            del self.updates[:drop]
            self.first += drop
        self.changed.notify_all()

    def snapshot(self) -> tuple[dict[str, Any], int]:
        with self.changed:
            return json.loads(json.dumps(self.state)), self.first + len(self.updates)

    def since(self, number: int, timeout: float) -> tuple[list[dict[str, Any]], int]:
        """Updates from `number` on (waiting up to `timeout` for one); the next number."""
        with self.changed:
            self.changed.wait_for(lambda: self.first + len(self.updates) > number, timeout)
            end = self.first + len(self.updates)
            if number < self.first:  # fell behind: the whole state instead
                return [json.loads(json.dumps(self.state))], end
            return self.updates[number - self.first :], end


def page() -> bytes:
    return resources.files("cornerfarm.cli").joinpath("dashboard.html").read_bytes()


def handler_for(progress: LiveProgress) -> type[BaseHTTPRequestHandler]:
    body = page()

    class Handler(BaseHTTPRequestHandler):
        server_version = "cornerfarm"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("web: %s %s", self.address_string(), format % args)

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                self._send(200, "text/html; charset=utf-8", body)
            elif path == "/state":
                state, _ = progress.snapshot()
                self._send(200, "application/json", json.dumps(state).encode())
            elif path == "/events":
                self._events()
            else:
                self._send(404, "text/plain", b"not found\n")

        def _send(self, code: int, kind: str, data: bytes) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(data)

        def _events(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            _, number = progress.snapshot()
            try:
                while True:
                    updates, number = progress.since(number, HEARTBEAT_S)
                    chunk = "".join(f"data: {json.dumps(u)}\n\n" for u in updates) or ": idle\n\n"
                    self.wfile.write(chunk.encode())
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                return  # the page was closed

    return Handler


def serve(bus: BusConfig, prefix: str, host: str, port: int, stop: threading.Event) -> None:
    """Serve the page until `stop` is set (BusError if the bus cannot be opened)."""
    keys = Keys(prefix)
    progress = LiveProgress(keys)

    def on_sample(sample: zenoh.Sample) -> None:  # on Zenoh's thread: nothing may escape
        key = str(sample.key_expr)
        body = progress_body(key, sample.payload.to_bytes())
        if body is not None:
            progress.on_sample(key, body)

    with open_session(bus) as session:
        subscriber = session.declare_subscriber(keys.progress_all, on_sample)
        for sample in ask_until_answered(session, keys.progress_all, 5.0):
            on_sample(sample)
        try:
            server = ThreadingHTTPServer((host, port), handler_for(progress))
        except OSError as exc:
            raise UsageError(
                f"monitor --web cannot serve on {host}:{port}: {exc.strerror or exc} (is "
                "another program on that port? choose another with --port, or --host)"
            ) from None
        server.daemon_threads = True
        thread = threading.Thread(target=server.serve_forever, name="web", daemon=True)
        thread.start()
        where = f"http://{host if host not in ('', '0.0.0.0') else 'localhost'}:{port}/"
        log.info("web: the dashboard is at %s", where)
        print(f"dashboard at {where} (Ctrl-C to stop)", flush=True)
        try:
            stop.wait()
        finally:
            server.shutdown()
            server.server_close()
            subscriber.undeclare()
