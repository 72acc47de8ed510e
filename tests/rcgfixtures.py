"""Writes small rcssserver game logs (text ULG4/5/6 or JSON, plain or gzipped) for tests.

A log is a list of staged corner kicks. Each corner gives the defenders' positions in
the canonical corner frame (attacker towards +x, ball at the y < 0 corner); the writer
turns them into server coordinates for the side that kicks and the corner used, writes a
few set-up frames (with the defenders still moving, so that only the last frame before
play_on holds the given positions), the kick, and a few frames of play after it.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

BALL_CORNER = (51.5, -33.0)
ATTACKERS = (*((30.0 + 2 * k, -15.0 + 3 * k) for k in range(10)), (51.0, -33.5))
"""The kicking team's (canonical) positions: ten players and the corner taker."""


@dataclass(frozen=True)
class StagedCorner:
    """One corner kick: who kicks, which corner, the defence, and what ends the set-up."""

    defenders: Sequence[tuple[float, float]]
    kicking: str = "l"
    far_side: bool = False
    """False: the ball at the corner with server y < 0 for 'l' (> 0 for 'r'); True: the other."""
    ends_with: str = "play_on"
    setup_frames: int = 3
    disabled: Sequence[int] = field(default_factory=tuple)
    """Uniform numbers of defenders to write as not on the field (state 0)."""
    mode: str = "corner_kick"
    """The set play (its play mode without the side): free_kick, kick_in, ..."""
    ball: tuple[float, float] = BALL_CORNER
    """Where the ball is, canonical frame."""


def to_server(point: tuple[float, float], kicking: str, far_side: bool) -> tuple[float, float]:
    """Canonical corner frame -> server coordinates for this kicking side and corner."""
    x, y = point
    if far_side:
        y = -y
    return (x, y) if kicking == "l" else (-x, -y)


def write_log(
    path: Path,
    corners: Sequence[StagedCorner],
    *,
    left: str = "Attack",
    right: str = "Defend",
    version: int | str = 6,
    compress: bool = False,
) -> Path:
    """Write a log of `corners` in `version` (4, 5, 6 or "json"); gzip it if `compress`."""
    records = list(_records(corners, left, right))
    text = _json(records) if version == "json" else _text(records, int(version))
    data = text.encode("utf-8")
    path.write_bytes(gzip.compress(data) if compress else data)
    return path


def _records(corners: Sequence[StagedCorner], left: str, right: str) -> list[tuple]:
    """Neutral records: ("mode", t, name) / ("team", t, l, r) / ("show", t, ball, players)."""
    out: list[tuple] = [("mode", 1, "before_kick_off"), ("team", 1, left, right)]
    t = 1
    out.append(("show", t, (0.0, 0.0), _line_up()))
    last: tuple = ()
    for corner in corners:
        t += 1
        defending = "r" if corner.kicking == "l" else "l"
        ball = to_server(corner.ball, corner.kicking, corner.far_side)
        out.append(("mode", t, f"{corner.mode}_{corner.kicking}"))
        for step in range(corner.setup_frames, -1, -1):
            players = []
            for unum, spot in enumerate(ATTACKERS, start=1):
                x, y = to_server(spot, corner.kicking, corner.far_side)
                players.append((corner.kicking, unum, 0x1, x, y))
            for unum, spot in enumerate(corner.defenders, start=1):
                x, y = to_server(spot, corner.kicking, corner.far_side)
                state = 0 if unum in corner.disabled else (0x9 if unum == 1 else 0x1)
                players.append((defending, unum, state, x - 1.5 * step, y + 0.5 * step))
            last = tuple(players)
            out.append(("show", t, ball, last))
            if step:
                t += 1
        t += 1
        out.append(("mode", t, corner.ends_with))
        for step in range(1, 3):
            last = tuple((s, u, st, x * 0.5, y * 0.5) for s, u, st, x, y in last)
            out.append(("show", t, (ball[0] - step, ball[1] * 0.8), last))
            t += 1
    out.append(("mode", t, "time_over"))
    return out


def _line_up() -> tuple:
    players = [("l", u, 0x1, -5.0 * u, 0.0) for u in range(1, 12)]
    players += [("r", u, 0x1, 5.0 * u, 0.0) for u in range(1, 12)]
    return tuple(players)


def _text(records: list[tuple], version: int) -> str:
    lines = [f"ULG{version}", "(server_param (ckick_margin 1)(goal_width 14.02))"]
    lines.append("(player_param (player_types 18)(pt_max 1))")
    lines.append("(player_type (id 0)(player_speed_max 1.05))")
    for record in records:
        kind, t = record[0], record[1]
        if kind == "mode":
            lines.append(f"(playmode {t} {record[2]})")
        elif kind == "team":
            lines.append(f"(team {t} {record[2]} {record[3]} 0 0)")
        else:
            lines.append(_text_show(t, record[2], record[3], version))
    lines.append('(msg 9999 1 "(result 0 end)")')
    return "\n".join(lines) + "\n"


def _text_show(t: int, ball: tuple[float, float], players: tuple, version: int) -> str:
    parts = [f"(show {t} ((b) {ball[0]:g} {ball[1]:g} 0 0)"]
    stamina = "(s 8000 1 1)" if version == 4 else "(s 8000 1 1 130600)"
    focus = " (fp 0 0)" if version >= 6 else ""
    for side, unum, state, x, y in players:
        flag = f"{state:#x}" if state else "0"
        parts.append(
            f" (({side} {unum}) 0 {flag} {x:.4f} {y:.4f} 0 0 0 0 (v h 90){focus} {stamina}"
            " (c 0 0 0 0 0 0 0 0 0 0 0))"
        )
    return "".join(parts) + ")"


def _json(records: list[tuple]) -> str:
    items = ['{"version":"19.0.0"}', '{"timestamp":"2026-01-01T00:00:00+0000"}']
    items.append('{"server_param":{"ckick_margin":1,"goal_width":14.02}}')
    for record in records:
        kind, t = record[0], record[1]
        if kind == "mode":
            items.append(json.dumps({"playmode": {"time": t, "mode": record[2]}}))
        elif kind == "team":
            body = {"time": t, "l": {"name": record[2], "score": 0}}
            body["r"] = {"name": record[3], "score": 0}
            items.append(json.dumps({"team": body}, separators=(",", ":")))
        else:
            ball = {"x": record[2][0], "y": record[2][1], "vx": 0, "vy": 0}
            players = [
                {"side": s, "unum": u, "type": 0, "state": st, "x": x, "y": y, "vx": 0, "vy": 0}
                for s, u, st, x, y in record[3]
            ]
            show = {"show": {"time": t, "ball": ball, "players": players}}
            items.append(json.dumps(show, separators=(",", ":")))
    return "[\n" + ",\n".join(items) + "\n]\n"
