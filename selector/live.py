"""The Selector during a match: a monitor client of rcssserver that places the opponent
after every corner kick (and every other set play the campaign studies) it defends.

`LivePlacer` is the pure part: each set play adds to its defending team's set plays of
that kind, and the team is placed again, for that set play, from all of them (a
campaign opponent by name, as `place` does): one cluster per situation.
`watch` is the I/O: it speaks the monitor protocol over UDP (`common/opponents/monitor.py`)
and hands each corner, as soon as it is kicked, to the placer.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from cornerfarm.common.errors import BusError, CornerfarmError, SelectionError
from cornerfarm.common.opponents.distributions import (
    DefendedCorner,
    defended_corners,
    on_the_pitch,
    team_from_corners,
)
from cornerfarm.common.opponents.monitor import DISPBYE, DISPINIT, MonitorEvents
from cornerfarm.common.opponents.positions import SUPPORT_POINTS
from cornerfarm.common.opponents.rcglog import LogEvent, PlayModeChange
from cornerfarm.common.situations import Situation, one
from cornerfarm.selector.data import SelectorData
from cornerfarm.selector.placement import Selection, place

log = logging.getLogger(__name__)

FIRST_REPLY_S = 10.0
"""How long `watch` keeps asking a server that does not answer."""
QUIET_S = 30.0
"""A server silent this long is asked once more, for RECONNECT_S; then it is gone (the
match ended, or it was killed)."""
RECONNECT_S = 2.0
GAME_OVER = "time_over"


@dataclass(frozen=True)
class LivePlacement:
    """One placement after a corner: the Selector's answer and what it came from."""

    selection: Selection
    corner: DefendedCorner
    corners_seen: int
    """Corners of this team seen so far in the match."""
    kicked_at: float
    """time.monotonic() when the monitor message with the kick arrived."""

    def describe(self) -> str:
        s = self.selection
        where = (
            f"{s.cluster} (known team)"
            if s.distance is None
            else f"{s.cluster} at {s.distance:.2f} m"
            + (" (beyond the clustering threshold)" if s.beyond_threshold else "")
        )
        sure = f", posterior mean {s.mean:.3f}" if s.mean is not None else ""
        situation = self.corner.situation
        play = "corner" if situation == Situation.CORNER_KICK else one(situation)
        return (
            f"cycle {self.corner.time}: {s.team} defended {play} {self.corners_seen}; "
            f"cluster {where}; formation {s.formation}{sure}"
        )

    def to_dict(self) -> dict:
        return {
            **self.selection.to_dict(),
            "cycle": self.corner.time,
            "corners_seen": self.corners_seen,
        }


class LivePlacer:
    """Corners in, placements out; see the module docstring."""

    def __init__(
        self,
        data: SelectorData | Mapping[Situation, SelectorData],
        team: str | None = None,
        us: str | None = None,
    ):
        """`data`: the Selector's data of each set play watched (one: corner kicks)."""
        self.data = {data.situation: data} if isinstance(data, SelectorData) else dict(data)
        self.team = team
        self.us = us
        self.seen: dict[tuple[str, Situation], list[DefendedCorner]] = {}
        self.known = {s: {m.name for m in d.members} for s, d in self.data.items()}

    @property
    def situations(self) -> tuple[Situation, ...]:
        return tuple(self.data)

    def watched(self, defender: str) -> bool:
        return (self.team is None or defender == self.team) and defender != self.us

    def corner(self, corner: DefendedCorner, kicked_at: float) -> LivePlacement | None:
        """The placement of the corner's defending team, if it is watched and can be
        placed (a team the Selector cannot place is logged, and watched on)."""
        if not self.watched(corner.defender) or not corner.positions:
            return None
        if corner.situation not in self.data:
            return None
        if not on_the_pitch(corner.positions):
            log.warning("live: %s's corner at cycle %d has a position that is not a number; "
                        "skipped", corner.defender, corner.time)  # fmt: skip
            return None
        corners = self.seen.setdefault((corner.defender, corner.situation), [])
        corners.append(corner)
        name = corner.defender
        d = self.data[corner.situation]
        try:
            observed = None
            if name not in self.known[corner.situation]:
                support = d.support or SUPPORT_POINTS
                observed = team_from_corners(name, corners, d.partition, support)
            selection = place(
                name,
                observed,
                d.members,
                d.associations,
                d.formations,
                d.metric,
                d.threshold,
                d.estimates,
            )
        except SelectionError as exc:  # watched on: later corners may place it
            log.warning("live: %s after corner %d: %s", name, len(corners), exc)
            return None
        except CornerfarmError as exc:  # this corner cannot be used: forgotten
            corners.pop()
            log.warning("live: %s's corner at cycle %d skipped: %s", name, corner.time, exc)
            return None
        return LivePlacement(selection, corner, len(corners), kicked_at)


def watch(
    host: str,
    port: int,
    placer: LivePlacer,
    on_placement: Callable[[LivePlacement], None],
    *,
    stop: threading.Event | None = None,
    first_reply_s: float = FIRST_REPLY_S,
    quiet_s: float = QUIET_S,
) -> int:
    """Watch one match until it ends (time over, the server silent `quiet_s`, or `stop`);
    returns the corners placed. BusError when no server answers at host:port."""
    stop = stop or threading.Event()
    arrivals: list[float] = []
    placed = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.2)
        server = _connect(sock, host, port, first_reply_s, stop)
        log.info("live: watching the match on %s:%d as a monitor", host, port)
        try:
            events = _events(sock, server, (host, port), quiet_s, stop, arrivals)
            for corner in defended_corners(
                events, skip_unreadable=True, situation=placer.situations
            ):
                placement = placer.corner(corner, arrivals[-1])
                if placement is not None:
                    placed += 1
                    on_placement(placement)
        finally:
            with contextlib.suppress(OSError):
                sock.sendto(DISPBYE, server[0])
    return placed


def _connect(
    sock: socket.socket, host: str, port: int, patience: float, stop: threading.Event
) -> list[tuple[str, int]]:
    """Send dispinit until the server answers; returns [its address] (it answers from a
    port of its own for this monitor), kept in a list so that it may change."""
    deadline = time.monotonic() + patience
    while not stop.is_set():
        try:
            sock.sendto(DISPINIT, (host, port))
            data, address = sock.recvfrom(65536)
            # Its source address is the kernel's choice (127.0.0.1 for a hostname that
            # maps to 127.0.1.1, another interface of a server with several): not checked.
            if data.startswith(b"(error"):  # e.g. no_more_monitor: it will not have us
                reason = data.rstrip(b"\x00").decode("utf-8", "replace")[:80]
                raise BusError(f"rcssserver at {host}:{port} refused this monitor: {reason}")
            return [address]
        except TimeoutError:
            if time.monotonic() > deadline:
                break
        except OSError as exc:  # e.g. ECONNREFUSED from a port nobody holds
            if time.monotonic() > deadline:
                raise BusError(f"no rcssserver at {host}:{port}: {exc}") from exc
            time.sleep(0.2)
    raise BusError(
        f"no rcssserver answered at {host}:{port} within {patience:g} s (is it running, "
        "and is this its player port?)"
    )


def _events(
    sock: socket.socket,
    server: list[tuple[str, int]],
    asked: tuple[str, int],
    quiet_s: float,
    stop: threading.Event,
    arrivals: list[float],
) -> Iterator[LogEvent]:
    """The match's events, read only from the server's own address. A server silent for
    `quiet_s` is asked once more (a restarted one registers this monitor again); one that
    does not answer has ended the match."""
    parser = MonitorEvents(f"monitor {server[0][0]}:{server[0][1]}")
    last = time.monotonic()
    strangers = 0
    while not stop.is_set():
        try:
            data, address = sock.recvfrom(65536)
        except TimeoutError:
            if time.monotonic() - last > quiet_s:
                try:
                    server[0] = _connect(sock, *asked, RECONNECT_S, stop)[0]
                except BusError:
                    log.info("live: the server has been silent for %g s; the match is over",
                             quiet_s)  # fmt: skip
                    return
                log.info("live: the server answered again; watching on")
                last = time.monotonic()
            continue
        if address != server[0]:
            strangers += 1
            if strangers in (1, 100, 10_000):
                log.warning("live: %d datagram(s) from %s:%d, not the server, ignored",
                            strangers, *address)  # fmt: skip
            continue
        last = time.monotonic()
        arrivals.append(last)
        del arrivals[:-1]
        for event in parser.feed(data):
            yield event
            if isinstance(event, PlayModeChange) and event.mode == GAME_OVER:
                log.info("live: time over")
                return
