"""Streaming reader of rcssserver game logs (.rcg): text ULG4/5/6 and rcssserver 19's JSON.

The reader yields play-mode changes, team-name changes and show frames in file order,
one line at a time, so a 6000-cycle log is read in constant memory. A show frame keeps
its raw line and is decoded only on request (`ShowFrame.snapshot()`): finding corner
kicks needs one frame in a few hundred. Gzip is recognised by its magic bytes, not by
the file name. Any problem raises LogFormatError naming the file and the line, except
at the very end: a log still being written, or cut by a crash, ends in a line without
its newline, in a compressed stream without its end, or (JSON) without the closing
']'. Such a log is read up to its last complete record, with a warning, so that its
complete corners count.
"""

from __future__ import annotations

import gzip
import io
import logging
import re
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import IO

from cornerfarm.common.errors import LogFormatError
from cornerfarm.common.opponents import rcgjson

log = logging.getLogger(__name__)

GZIP_MAGIC = b"\x1f\x8b"
TEXT_VERSIONS = ("4", "5", "6")
"""Text log versions read here (the header line is ULG4, ULG5 or ULG6)."""
STATE_DISABLED = 0
"""A player's state word is 0 when the player is not on the field."""
STATE_GOALIE = 0x8
"""The state bit of a goalkeeper."""


class LogFormat(StrEnum):
    """The on-disk format of a game log."""

    ULG4 = "ULG4"
    ULG5 = "ULG5"
    ULG6 = "ULG6"
    JSON = "json"


@dataclass(frozen=True, slots=True)
class PlayModeChange:
    """`(playmode T MODE)`: the referee (or a trainer) changed the play mode."""

    line: int
    time: int
    mode: str


@dataclass(frozen=True, slots=True)
class TeamChange:
    """`(team T LEFT RIGHT SCORE_L SCORE_R)`: names or score changed; None for 'null'."""

    line: int
    time: int
    left: str | None
    right: str | None
    score_left: int
    score_right: int


@dataclass(frozen=True, slots=True)
class PlayerPos:
    """One player in a show frame: side 'l' or 'r', uniform number, state word, position."""

    side: str
    unum: int
    state: int
    x: float
    y: float

    @property
    def on_field(self) -> bool:
        return self.state != STATE_DISABLED

    @property
    def goalie(self) -> bool:
        return bool(self.state & STATE_GOALIE)


@dataclass(frozen=True, slots=True)
class Snapshot:
    """A decoded show frame: the ball's and every player's position."""

    time: int
    ball: tuple[float, float]
    players: tuple[PlayerPos, ...]


@dataclass(frozen=True, slots=True)
class ShowFrame:
    """One `(show T ...)` line, decoded on demand with `snapshot()`."""

    source: str
    line: int
    time: int
    raw: str
    format: LogFormat

    def snapshot(self) -> Snapshot:
        if self.format is LogFormat.JSON:
            return _json_snapshot(self)
        return _text_snapshot(self)


LogEvent = PlayModeChange | TeamChange | ShowFrame


def read_log(path: str | Path) -> Iterator[LogEvent]:
    """Yield the events of one game log in file order; raise LogFormatError on bad input."""
    source = str(path)
    try:
        stream = _open_text(Path(path))
    except OSError as exc:
        raise LogFormatError(f"{source}: cannot open the game log: {exc.strerror or exc}") from exc
    with stream:
        lines = _numbered_lines(stream, source)
        first = _first_line(lines, source)
        if first is None:
            raise LogFormatError(f"{source}:1: empty file, expected a game log (ULG4/5/6 or JSON)")
        number, header = first
        stripped = header.strip()
        if stripped.startswith("ULG"):
            yield from _text_events(lines, source, number, stripped)
        elif stripped.startswith("["):
            yield from _json_events(lines, source, number, header)
        else:
            raise LogFormatError(
                f"{source}:{number}: expected a game log header 'ULG4', 'ULG5', 'ULG6' or '[' "
                f"(rcssserver JSON log), got {_excerpt(stripped)!r}"
            )


def _open_text(path: Path) -> IO[str]:
    raw = open(path, "rb")  # noqa: SIM115 - closed by the wrapper that owns it
    magic = raw.peek(2)[:2] if hasattr(raw, "peek") else b""
    binary: IO[bytes] = gzip.GzipFile(fileobj=raw, mode="rb") if magic == GZIP_MAGIC else raw
    text = io.TextIOWrapper(binary, encoding="utf-8", errors="replace", newline=None)
    if binary is not raw:
        # GzipFile does not close a file object it was given; make closing the text close it.
        original_close = text.close

        def close() -> None:
            original_close()
            raw.close()

        text.close = close  # type: ignore[method-assign]
    return text


def _numbered_lines(stream: IO[str], source: str) -> Iterator[tuple[int, str]]:
    number = 0
    try:
        for number, line in enumerate(stream, start=1):
            yield number, line
    except EOFError:
        _ends_early(source, number + 1, "the compressed stream ends early")
    except (gzip.BadGzipFile, zlib.error) as exc:
        raise LogFormatError(f"{source}:{number + 1}: corrupt compressed data ({exc})") from exc


def _ends_early(source: str, number: int, what: str) -> None:
    log.warning(
        "%s:%d: %s (a log still being written, or cut); read up to its last complete record",
        source,
        number,
        what,
    )


def _first_line(lines: Iterator[tuple[int, str]], source: str) -> tuple[int, str] | None:
    for number, line in lines:
        if line.strip():
            if "\x00" in line:
                raise LogFormatError(
                    f"{source}:{number}: binary data; only text (ULG4/5/6) and JSON logs are "
                    "read (convert older binary logs with rcgconvert)"
                )
            return number, line
    return None


def _excerpt(text: str, width: int = 40) -> str:
    return text if len(text) <= width else text[:width] + "..."


# --- text logs (ULG4, ULG5, ULG6) -------------------------------------------------------

_IGNORED_TEXT = ("(server_param", "(player_param", "(player_type", "(msg ", "(draw ")


def _text_events(
    lines: Iterator[tuple[int, str]], source: str, number: int, header: str
) -> Iterator[LogEvent]:
    version = header[3:]
    if version not in TEXT_VERSIONS:
        raise LogFormatError(
            f"{source}:{number}: unsupported log version {header!r}; "
            "expected ULG4, ULG5 or ULG6 (text) or a JSON log"
        )
    fmt = LogFormat(header)
    for number, line in lines:
        text = line.rstrip("\n\r")
        if not text:
            continue
        if not line.endswith("\n") and not _complete(text):
            _ends_early(source, number, "the last line is cut short")
            return
        if text.startswith("(show "):
            if not text.endswith(")"):
                raise _bad(source, number, "a (show ...) record cut short (truncated line)")
            end = text.find(" ", 6)
            time = _int(text[6:end], source, number, "the show time")
            yield ShowFrame(source, number, time, text, fmt)
        elif text.startswith("(playmode "):
            parts = text[1:-1].split() if text.endswith(")") else []
            if len(parts) != 3:
                raise _bad(source, number, f"expected (playmode TIME MODE), got {_excerpt(text)!r}")
            time = _int(parts[1], source, number, "the playmode time")
            yield PlayModeChange(number, time, parts[2])
        elif text.startswith("(team "):
            parts = text[1:-1].split() if text.endswith(")") else []
            if len(parts) not in (6, 10):
                raise _bad(
                    source, number, f"expected (team TIME LEFT RIGHT SL SR), got {_excerpt(text)!r}"
                )
            time = _int(parts[1], source, number, "the team time")
            left, right = (None if name == "null" else name for name in parts[2:4])
            score_l = _int(parts[4], source, number, "the left score")
            score_r = _int(parts[5], source, number, "the right score")
            yield TeamChange(number, time, left, right, score_l, score_r)
        elif text.startswith(_IGNORED_TEXT) or (text.startswith("(") and text.endswith(")")):
            if not text.endswith(")"):
                raise _bad(source, number, "a record cut short (truncated line)")
        else:
            raise _bad(source, number, f"expected a (...) record, got {_excerpt(text)!r}")


def _complete(text: str) -> bool:
    """Whether a text record's parentheses close (a cut record's do not)."""
    return text.startswith("(") and text.count("(") == text.count(")") and text.endswith(")")


_BALL = re.compile(r"\(\(b\) (\S+) (\S+)")
_PLAYER = re.compile(r"\(\(([lr]) (\d+)\) \S+ (\S+) (\S+) (\S+)")


def _text_snapshot(frame: ShowFrame) -> Snapshot:
    ball = _BALL.search(frame.raw)
    if ball is None:
        raise _bad(frame.source, frame.line, "a (show ...) record without the ball ((b) x y ...)")
    try:
        players = tuple(
            PlayerPos(side, int(unum), int(state, 0), float(x), float(y))
            for side, unum, state, x, y in _PLAYER.findall(frame.raw)
        )
        position = (float(ball.group(1)), float(ball.group(2)))
    except ValueError as exc:
        raise _bad(
            frame.source, frame.line, f"a number in the show record is malformed ({exc})"
        ) from exc
    return Snapshot(frame.time, position, players)


# --- JSON logs (rcssserver 19) -----------------------------------------------------------

_JSON_TIME = re.compile(r'"time"\s*:\s*(-?\d+)')


def _json_events(
    lines: Iterator[tuple[int, str]], source: str, number: int, header: str
) -> Iterator[LogEvent]:
    pending, closes, cut = rcgjson.header_items(
        header.strip()[1:], source, number, whole=header.endswith("\n")
    )
    closed = False
    for item_number, item in _chain([*pending, *([(number, "]")] if closes else [])], lines):
        text = item.strip().strip(",").strip()
        if not text:
            continue
        if not item.endswith("\n") and text != "]" and not rcgjson.complete(text):
            _ends_early(source, item_number, "the last line is cut short")
            return
        if text == "]":
            closed = True
            continue
        if closed:
            raise _bad(source, item_number, "data after the closing ']' of the JSON log")
        if text.startswith('{"show"'):
            if not text.endswith("}}"):
                raise _bad(source, item_number, "a show object cut short (truncated line)")
            match = _JSON_TIME.search(text, 0, 40)
            if match is None:
                raise _bad(source, item_number, "a show object without its time")
            yield ShowFrame(source, item_number, int(match.group(1)), text, LogFormat.JSON)
            continue
        if text.endswith(("{", "[", ":")):
            raise _bad(
                source,
                item_number,
                "an item spread over several lines (indented JSON); this reader takes one "
                "item per line, as rcssserver writes, or the whole log on one line",
            )
        obj = rcgjson.item(text, source, item_number)
        if "show" in obj:  # spaced otherwise than rcssserver writes it
            body = rcgjson.body(obj, "show", source, item_number)
            time = rcgjson.integer(body, "time", source, item_number)
            yield ShowFrame(source, item_number, time, text, LogFormat.JSON)
        elif "playmode" in obj:
            body = rcgjson.body(obj, "playmode", source, item_number)
            mode = body.get("mode")
            if not isinstance(mode, str):
                raise _bad(source, item_number, "a playmode object without a text 'mode'")
            yield PlayModeChange(
                item_number, rcgjson.integer(body, "time", source, item_number), mode
            )
        elif "team" in obj:
            body = rcgjson.body(obj, "team", source, item_number)
            sides = [body.get("l") or {}, body.get("r") or {}]
            names = [side.get("name") if isinstance(side, dict) else None for side in sides]
            scores = [side.get("score", 0) if isinstance(side, dict) else 0 for side in sides]
            yield TeamChange(
                item_number,
                rcgjson.integer(body, "time", source, item_number),
                names[0] if isinstance(names[0], str) else None,
                names[1] if isinstance(names[1], str) else None,
                *(rcgjson.score(score, source, item_number) for score in scores),
            )
    if cut:
        _ends_early(source, number, "the first line is cut short")
    elif not closed:
        _ends_early(source, number, "the JSON log has no closing ']'")


def _chain(
    first: list[tuple[int, str]], rest: Iterator[tuple[int, str]]
) -> Iterator[tuple[int, str]]:
    yield from first
    yield from rest


def _json_snapshot(frame: ShowFrame) -> Snapshot:
    obj = rcgjson.item(frame.raw, frame.source, frame.line)
    body = rcgjson.body(obj, "show", frame.source, frame.line)
    try:
        ball_obj = body["ball"]
        entries = body["players"]
        ball = (float(ball_obj["x"]), float(ball_obj["y"]))  # type: ignore[index]
        players = tuple(
            PlayerPos(str(p["side"]), int(p["unum"]), int(p["state"]), float(p["x"]), float(p["y"]))
            for p in entries  # type: ignore[attr-defined]
        )
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise _bad(
            frame.source, frame.line, f"a show object lacks the ball or a player field ({exc!r})"
        ) from exc
    return Snapshot(frame.time, ball, players)


# --- shared helpers ----------------------------------------------------------------------


def _int(text: str, source: str, number: int, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise _bad(source, number, f"{what} is not an integer: {_excerpt(text)!r}") from None


_bad = LogFormatError.at
