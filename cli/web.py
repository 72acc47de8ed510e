"""`cornerfarm monitor --web`: the progress topics as one live page in a browser.

The standard library's threading HTTP server serves two paths:
- `/`: the page (`dashboard.html`, no external files: it draws the posterior densities
  itself from the Beta parameters the cluster topics carry), with the progress of the
  moment inside it, so that its first view is complete without another request;
- `/state`: the progress as JSON, as `monitor --once --json` prints it, with the age
  of its summary; the page asks for it every second. Every request ends, so a headless
  browser's screenshot (with a virtual time budget or not) completes.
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


class LiveProgress:
    """The latest progress for any number of pages (thread-safe)."""

    def __init__(self, keys: Keys) -> None:
        self.keys = keys
        self.state: dict[str, Any] = empty_state()
        self.seen: dict[str, float] = {}
        """When the coordinator last published each worker (monotonic seconds)."""
        self.summary_at: float | None = None
        """When the last summary came (monotonic seconds)."""
        self.lock = threading.Lock()

    def on_sample(self, key: str, body: dict[str, Any], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self.lock:
            forget_quiet(self.state, self.seen, now)
            filed = file_progress(self.state, key, body, self.keys, self.seen, now)
            if filed and key == self.keys.progress_summary:
                self.summary_at = now

    def snapshot(self, now: float | None = None) -> dict[str, Any]:
        """The whole state, and how old its summary is (`summary_age_s`, None before one
        came): a page opened on a silent coordinator says so at once."""
        now = time.monotonic() if now is None else now
        with self.lock:
            forget_quiet(self.state, self.seen, now)
            state = json.loads(json.dumps(self.state))
            age = None if self.summary_at is None else round(now - self.summary_at, 1)
        return {**state, "summary_age_s": age}


INITIAL_MARK = b"/*INITIAL_STATE*/null"
"""Where the page's first state goes, so that it draws without waiting for a request."""


def page() -> bytes:
    return resources.files("cornerfarm.cli").joinpath("dashboard.html").read_bytes()


def page_with(template: bytes, state: dict[str, Any]) -> bytes:
    """The page with `state` in it (JSON that cannot close the script element)."""
    data = json.dumps(state).replace("</", "<\\/").encode()
    return template.replace(INITIAL_MARK, data, 1)


def handler_for(progress: LiveProgress) -> type[BaseHTTPRequestHandler]:
    template = page()

    class Handler(BaseHTTPRequestHandler):
        server_version = "cornerfarm"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("web: %s %s", self.address_string(), format % args)

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                self._send(
                    200, "text/html; charset=utf-8", page_with(template, progress.snapshot())
                )
            elif path == "/state":
                self._send(200, "application/json", json.dumps(progress.snapshot()).encode())
            else:
                self._send(404, "text/plain", b"not found\n")

        def _send(self, code: int, kind: str, data: bytes) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(data)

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
