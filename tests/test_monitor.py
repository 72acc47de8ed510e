"""The monitor protocol as log events: a match seen live gives the corners its log gives."""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time
from pathlib import Path

import pytest

from cornerfarm.common.errors import BusError, LogFormatError
from cornerfarm.common.opponents.distributions import defended_corners
from cornerfarm.common.opponents.monitor import PLAY_MODES, MonitorEvents
from cornerfarm.common.opponents.rcglog import PlayModeChange, ShowFrame, TeamChange, read_log
from cornerfarm.selector.data import read_db
from cornerfarm.selector.live import LivePlacer, watch

from .rcgfixtures import StagedCorner, write_log
from .test_selector import HIGH, NEAR_PACKED, PACKED, positions_db


def as_monitor(log: Path) -> list[str]:
    """The messages a monitor would have received during the match of `log`: each show
    with the play mode's id and the team names inline, as rcssserver sends them."""
    mode, teams, out = 0, "(tm null null 0 0)", []
    for event in read_log(log):
        if isinstance(event, PlayModeChange):
            mode = PLAY_MODES.index(event.mode)
        elif isinstance(event, TeamChange):
            teams = f"(tm {event.left or 'null'} {event.right or 'null'} 0 0)"
        elif isinstance(event, ShowFrame):
            head, rest = event.raw.split(" ((b)", 1)
            out.append(f"{head} (pm {mode}) {teams} ((b){rest}\x00")
    return out


def test_a_match_seen_live_gives_the_corners_of_its_log(tmp_path: Path) -> None:
    log = write_log(
        tmp_path / "m.rcg",
        [
            StagedCorner(PACKED),
            StagedCorner(HIGH, "r"),
            StagedCorner(PACKED, ends_with="foul_charge_r"),
        ],
    )
    parser = MonitorEvents()
    live = list(defended_corners(e for m in as_monitor(log) for e in parser.feed(m.encode())))
    logged = list(defended_corners(read_log(log)))
    assert len(live) == len(logged) == 2
    for a, b in zip(live, logged, strict=True):
        assert (a.defender, a.attacker, a.time) == (b.defender, b.attacker, b.time)
        assert [c for p in a.positions for c in p] == pytest.approx(
            [c for p in b.positions for c in p]
        )
        assert a.players == b.players


def test_init_and_board_messages_are_no_events() -> None:
    parser = MonitorEvents()
    for message in (
        b"(server_param (goal_width 14.02))\x00",
        b'(msg 0 1 "(team_graphic_l ...)")\x00',
        b"",
    ):
        assert parser.feed(message) == []
    assert parser.feed("(show 1 (pm 99) ((b) 0 0 0 0))")[0].mode == "mode_99"


def test_the_live_placer_places_the_watched_team_after_each_corner(tmp_path: Path) -> None:
    db = positions_db(tmp_path)
    log = write_log(tmp_path / "m.rcg", [StagedCorner(NEAR_PACKED)] * 2, right="Visitor")
    placer = LivePlacer(read_db(db), us="Attack")
    placements = [placer.corner(c, 0.0) for c in defended_corners(read_log(log))]
    assert [p.corners_seen for p in placements if p] == [1, 2]
    assert {p.selection.formation for p in placements if p} == {"F2"}
    assert "Visitor defended corner 2" in placements[-1].describe()  # type: ignore[union-attr]
    only_them = LivePlacer(read_db(db), team="Someone")
    assert all(only_them.corner(c, 0.0) is None for c in defended_corners(read_log(log)))


PLAY_ON = PLAY_MODES.index("play_on")
TIME_OVER = f"(show 9999 (pm {PLAY_MODES.index('time_over')}) ((b) 0 0 0 0))\x00".encode()


def test_late_shows_are_dropped_a_restart_is_followed_and_huge_numbers_are_no_show() -> None:
    parser = MonitorEvents()
    assert parser.feed(f"(show 500 (pm {PLAY_ON}) ((b) 0 0 0 0))")  # play_on
    assert parser.feed("(show 498 (pm 11) ((b) 0 0 0 0))") == []  # came late: dropped
    assert parser.feed(f"(show 500 (pm {PLAY_ON}) ((b) 0 0 0 0))")  # the same time: kept
    assert parser.late == 1
    assert parser.feed(f"(show 3 (pm {PLAY_ON}) ((b) 0 0 0 0))")  # a server counting from 0 again
    assert parser.feed("(show " + "9" * 5000 + f" (pm {PLAY_ON}) ((b) 0 0 0 0))") == []
    modes = parser.feed("(show 4 (pm " + "9" * 5000 + ") ((b) 0 0 0 0))")
    assert not any(isinstance(e, PlayModeChange) for e in modes)


def test_live_skips_a_corner_it_cannot_read_and_a_log_names_it(tmp_path: Path) -> None:
    log = write_log(tmp_path / "m.rcg", [StagedCorner(PACKED), StagedCorner(PACKED)])
    messages = as_monitor(log)
    # the first corner's last frame before the kick loses its ball
    kick = next(i for i, m in enumerate(messages) if f"(pm {PLAY_ON})" in m and i > 0)
    head, rest = messages[kick - 1].split(" ((b)", 1)
    messages[kick - 1] = head + " ((x)" + rest
    parser = MonitorEvents()
    events = [e for m in messages for e in parser.feed(m.encode())]
    assert len(list(defended_corners(events, skip_unreadable=True))) == 1
    with pytest.raises(LogFormatError):
        list(defended_corners(events))


def test_a_corner_with_a_position_that_is_no_number_is_skipped_not_kept(tmp_path: Path) -> None:
    db = positions_db(tmp_path)
    log = write_log(tmp_path / "m.rcg", [StagedCorner(NEAR_PACKED)] * 2, right="Stranger")
    first, second = list(defended_corners(read_log(log)))
    bad = dataclasses.replace(first, positions=((math.nan, 1.0), *first.positions[1:]))
    placer = LivePlacer(read_db(db), us="Attack")
    assert placer.corner(bad, 0.0) is None
    placed = placer.corner(second, 0.0)
    assert placed is not None and placed.corners_seen == 1  # the bad one was not kept


def test_watch_reads_only_its_server_and_follows_a_restarted_one(tmp_path: Path) -> None:
    """The test plays rcssserver's monitor side on loopback: a stranger's time_over is
    ignored, and after a silence the server, restarted on a new port, is followed."""
    db = positions_db(tmp_path)
    log = write_log(tmp_path / "m.rcg", [StagedCorner(NEAR_PACKED)] * 2, right="Stranger")
    messages = as_monitor(log)
    half = next(i for i, m in enumerate(messages) if f"(pm {PLAY_ON})" in m and i > 0) + 1
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind(("127.0.0.1", 0))
    placements: list[int] = []

    def server() -> None:
        _, monitor = listen.recvfrom(1024)  # dispinit
        first = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        first.bind(("127.0.0.1", 0))
        for m in messages[:half]:
            first.sendto(m.encode(), monitor)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.sendto(TIME_OVER, monitor)  # time_over
        time.sleep(0.8)  # silent: the watcher asks again
        _, monitor = listen.recvfrom(1024)
        second = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        second.bind(("127.0.0.1", 0))
        for m in messages[half:]:
            second.sendto(m.encode(), monitor)
        second.sendto(TIME_OVER, monitor)
        for s in (first, stranger, second):
            s.close()

    thread = threading.Thread(target=server, daemon=True)
    thread.start()
    placer = LivePlacer(read_db(db), us="Attack")
    port = listen.getsockname()[1]
    placed = watch(
        "127.0.0.1", port, placer, lambda p: placements.append(p.corners_seen), quiet_s=0.5
    )
    thread.join(5)
    listen.close()
    assert placed == 2 and placements == [1, 2]


def test_a_server_that_refuses_the_monitor_is_an_error_naming_why(tmp_path: Path) -> None:
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind(("127.0.0.1", 0))

    def server() -> None:
        _, monitor = listen.recvfrom(1024)
        listen.sendto(b"(error no_more_monitor)\x00", monitor)

    threading.Thread(target=server, daemon=True).start()
    placer = LivePlacer(read_db(positions_db(tmp_path)), us="Attack")
    with pytest.raises(BusError, match="refused this monitor: \\(error no_more_monitor\\)"):
        watch("127.0.0.1", listen.getsockname()[1], placer, lambda p: None)
    listen.close()
