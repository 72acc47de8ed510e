"""The monitor protocol as log events: a match seen live gives the corners its log gives."""

from __future__ import annotations

from pathlib import Path

import pytest

from cornerfarm.common.opponents.distributions import defended_corners
from cornerfarm.common.opponents.monitor import PLAY_MODES, MonitorEvents
from cornerfarm.common.opponents.rcglog import PlayModeChange, ShowFrame, TeamChange, read_log
from cornerfarm.coordinator.live import LivePlacer
from cornerfarm.coordinator.selector_db import read_db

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
