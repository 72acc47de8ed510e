"""The thin Zenoh layer: opening sessions from settings, and encoding helpers.

Everything that touches the `zenoh` module directly for configuration is here, so the
coordinator and workers speak in terms of endpoints and settings, not JSON5 keys.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from cornerfarm.common.campaign.model import BusMode
from cornerfarm.common.campaign.sections import endpoint_problem as endpoint_problem
from cornerfarm.common.errors import BusError, ConfigError

log = logging.getLogger(__name__)

MSGPACK = "application/msgpack"
JSON = "application/json"


@dataclass(frozen=True)
class BusConfig:
    """How to join the bus: as a router listening, or as a client of routers."""

    mode: BusMode = BusMode.CLIENT
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    lease_ms: int | None = None
    """Link lease; a cut link is noticed after this long (Zenoh's default is 10 s)."""
    config_file: Path | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    """Raw Zenoh settings (key path -> value), applied last: TLS, user/password, ..."""
    shared_memory: bool | None = None

    def __post_init__(self) -> None:
        try:  # a mode given as its name ("router") is kept as the enum
            object.__setattr__(self, "mode", BusMode(self.mode))
        except ValueError:
            known = ", ".join(BusMode)
            raise ConfigError(f"bus mode must be one of {known}, got {self.mode!r}") from None


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """A zenoh.Config from settings; ConfigError names a bad key or value."""
    try:
        conf = zenoh.Config.from_file(str(bus.config_file)) if bus.config_file else zenoh.Config()
    except (zenoh.ZError, OSError) as exc:
        raise ConfigError(
            f"cannot use Zenoh config file {bus.config_file}: {zenoh_reason(exc)}"
        ) from exc
    for endpoint in (*bus.listen, *bus.connect):
        if (problem := endpoint_problem(endpoint)) is not None:
            raise ConfigError(problem)
    settings: list[tuple[str, Any]] = [
        ("mode", str(bus.mode)),
        ("scouting/multicast/enabled", False),
    ]
    if bus.mode == BusMode.ROUTER:
        settings.append(("scouting/delay", 0))
    if bus.listen:
        settings.append(("listen/endpoints", list(bus.listen)))
    if bus.connect:
        settings.append(("connect/endpoints", list(bus.connect)))
    if bus.lease_ms is not None:
        settings.append(("transport/link/tx/lease", bus.lease_ms))
    if bus.shared_memory is not None:
        settings.append(("transport/shared_memory/enabled", bus.shared_memory))
    settings.extend(bus.overrides.items())
    for key, value in settings:
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:  # a wrong key or value: retrying cannot help
            raise ConfigError(
                f"bad Zenoh setting {key} = {json.dumps(value)}: {zenoh_reason(exc)} "
                "(a key under a section Zenoh leaves empty must be set as a whole, e.g. "
                "'connect/retry:{\"period_init_ms\": 50}')"
            ) from exc
    return conf


def open_session(bus: BusConfig) -> zenoh.Session:
    """Open a Zenoh session; BusError says which endpoint could not be reached or bound."""
    conf = zenoh_config(bus)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        if bus.mode == BusMode.ROUTER:
            raise BusError(
                f"cannot listen on {', '.join(bus.listen) or 'the bus'}: {zenoh_reason(exc)} "
                "(is another process, perhaps another coordinator, on that port? choose "
                "another with --listen or bus.listen; a TLS endpoint needs its certificates)"
            ) from exc
        raise BusError(
            f"cannot connect to {', '.join(bus.connect) or 'the bus'}: {zenoh_reason(exc)} "
            "(is the coordinator running, the endpoint right, and are TLS/credentials as the "
            "router expects?)"
        ) from exc


def zenoh_reason(exc: Exception) -> str:
    """Zenoh's message without the Rust source location it ends with."""
    return str(exc).split(" at /")[0].strip().rstrip("!.") or type(exc).__name__


def reply_payload(reply: zenoh.Reply) -> bytes | None:
    """The bytes of an ok reply, or None for an error reply (e.g. a time-out)."""
    if reply.ok is None:
        return None
    return reply.ok.payload.to_bytes()


def ask_until_answered(
    session: zenoh.Session, key: str, timeout: float, pause: float = 0.2
) -> list[zenoh.Sample]:
    """The ok replies to a query on `key`, asking again until one comes or `timeout` ends.

    A query that reaches no queryable ends at once with no reply: a coordinator that
    listens but has not yet declared its queryables (it does so a moment after its
    router comes up), or one restarting. Asking again within the caller's time-out
    turns that moment into a short wait instead of a "no coordinator" error.
    """
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        samples = [
            reply.ok for reply in session.get(key, timeout=max(left, 0.05)) if reply.ok is not None
        ]
        if samples or time.monotonic() + pause >= deadline:
            return samples
        time.sleep(pause)
