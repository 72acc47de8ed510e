"""From game logs to each team's defending distribution at corner kicks.

A corner kick is the play mode corner_kick_l (the left team kicks, the right team
defends) or corner_kick_r. The defending set-up is the last show frame before the mode
becomes play_on, i.e. the positions at the moment the kick is taken; a corner whose mode
changes to anything else first (a foul, a re-staged corner) was never taken and is
skipped. Positions are turned into the canonical corner frame of `partition`: the
attacker plays towards +x and the corner is on the y < 0 side.

Other set plays (`common/situations.py`: free_kick_l/r, indirect_free_kick_l/r,
kick_in_l/r) are read the same way, with positions relative to the ball: in the
attackers' frame (attacking +x), mirrored so that the ball is on the y <= 0 side, the
ball's place subtracted. A defence that shifts with the ball is then one defence
wherever the kick is taken; the goalkeeper, who stays on its line wherever the ball is,
is left out. Only set plays in the attacking half (ball x > 0 in that
frame) count: those are the ones a campaign stages; a goalkeeper's free kick in its own
area is no defence of a free kick.

A team's distribution is the mean, over all the corner kicks it defended in all the
logs read, of its block counts; it sums to 11. A corner defended by n != 11 players
(a red card, a player lost) counts each player 11 / n times, so that all corners weigh
the same. Its positions are the same corners' defenders pooled and compressed
(`positions.py`), for the partition-free distance.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cornerfarm.common.errors import LogFormatError
from cornerfarm.common.opponents import positions
from cornerfarm.common.opponents.partition import Partition
from cornerfarm.common.opponents.positions import MASS_TOLERANCE  # noqa: F401 (one for all)
from cornerfarm.common.opponents.rcglog import (
    LogEvent,
    PlayModeChange,
    ShowFrame,
    TeamChange,
    read_log,
)
from cornerfarm.common.situations import Situation

log = logging.getLogger(__name__)

PLAYERS = 11
KICK_TAKEN_MODE = "play_on"
LOG_SUFFIXES = (".rcg", ".rcg.gz", ".json", ".json.gz")
"""Files picked up when a directory is given instead of a log."""
NO_CORNERS = "no defended corner kicks"


@dataclass(frozen=True)
class DefendedCorner:
    """One corner kick as the defending team stood when it was taken."""

    source: str
    time: int
    defender: str
    attacker: str
    positions: tuple[tuple[float, float], ...]
    """The defenders on the field, in the canonical corner frame (relative to the ball
    for other set plays)."""
    players: tuple[int, ...] = ()
    """Their uniform numbers, in the same order."""
    situation: Situation = Situation.CORNER_KICK
    """The set play defended."""


@dataclass(frozen=True)
class TeamDistribution:
    """A team's mean block counts over the corner kicks it defended."""

    name: str
    corners: int
    distribution: tuple[float, ...]
    logs: tuple[str, ...] = ()
    positions: tuple[tuple[float, float], ...] = ()
    """Its defenders' positions compressed to equal-mass points (`positions.py`)."""
    position_error: float = 0.0
    """Metres per defender: the compression's stated error bound."""


@dataclass(frozen=True)
class Unplaced:
    """A team seen in the logs that has no distribution, and why."""

    name: str
    reason: str


@dataclass(frozen=True)
class LogProblem:
    """A log that could not be used (its corners are left out), with the reader's message."""

    source: str
    message: str


@dataclass(frozen=True)
class Collection:
    """What a set of logs yields: distributions, teams without one, and unusable logs."""

    teams: tuple[TeamDistribution, ...]
    unplaced: tuple[Unplaced, ...]
    problems: tuple[LogProblem, ...]
    logs_read: int


MAX_COORDINATE = 1000.0
"""Metres from the centre beyond which a position is no player's (the pitch is 105 x 68):
squared distances of such numbers would overflow the transport's costs."""


def set_play_modes(situation: Situation) -> dict[str, str]:
    """Play mode -> the side that takes the set play."""
    return {f"{situation}_l": "l", f"{situation}_r": "r"}


def defended_corners(
    events: Iterable[LogEvent],
    skip_unreadable: bool = False,
    situation: Situation | Iterable[Situation] = Situation.CORNER_KICK,
) -> Iterator[DefendedCorner]:
    """The set plays of `situation` (one or several; corner kicks by default) of one
    log, in order; see the module docstring for the rules. A frame that cannot be read
    ends a log with LogFormatError naming it; with `skip_unreadable` (a live match,
    where the next corner matters) its set play is skipped with a warning instead."""
    wanted = [situation] if isinstance(situation, Situation) else list(situation)
    modes = {m: (side, s) for s in wanted for m, side in set_play_modes(s).items()}
    played = Situation.CORNER_KICK
    names: tuple[str | None, str | None] = (None, None)
    kicking: str | None = None
    last_frame: ShowFrame | None = None
    for event in events:
        if isinstance(event, ShowFrame):
            if kicking is not None:
                last_frame = event
        elif isinstance(event, PlayModeChange):
            if kicking is not None and event.mode == KICK_TAKEN_MODE and last_frame is not None:
                corner = _corner(last_frame, kicking, names, skip_unreadable, played)
                if corner is not None:
                    yield corner
            kicking, played = modes.get(event.mode, (None, played))
            last_frame = None
        elif isinstance(event, TeamChange):
            names = (event.left, event.right)


def _corner(
    frame: ShowFrame,
    kicking: str,
    names: tuple[str | None, str | None],
    skip: bool = False,
    situation: Situation = Situation.CORNER_KICK,
) -> DefendedCorner | None:
    defending = "r" if kicking == "l" else "l"
    attacker, defender = (names[0], names[1]) if kicking == "l" else (names[1], names[0])
    if defender is None or attacker is None:
        log.warning(
            "%s:%d: corner kick before both teams are named; skipped", frame.source, frame.line
        )
        return None
    try:
        snapshot = frame.snapshot()
    except LogFormatError as exc:
        if not skip:
            raise  # it names the file and the line already
        return _unusable(frame, str(exc), skip)
    except ValueError as exc:
        return _unusable(frame, str(exc), skip)
    sx = 1.0 if kicking == "l" else -1.0
    sy = sx if snapshot.ball[1] * sx <= 0 else -sx
    on_field = [p for p in snapshot.players if p.side == defending and p.on_field]
    positions = tuple((p.x * sx, p.y * sy) for p in on_field)
    if situation != Situation.CORNER_KICK:
        bx, by = snapshot.ball[0] * sx, snapshot.ball[1] * sy
        if not bx > 0.0:  # not in the attacking half (NaN neither): no staged set play
            return None
        outfield = [i for i, p in enumerate(on_field) if not p.goalie]
        positions = tuple((positions[i][0] - bx, positions[i][1] - by) for i in outfield)
        on_field = [on_field[i] for i in outfield]
    players = tuple(p.unum for p in on_field)
    if not on_the_pitch(positions):
        problem = f"a defender's position is not a number on or near the pitch: {positions}"
        return _unusable(frame, problem, skip)
    if not positions:  # it would count as a defence of nobody (all-zero blocks)
        log.warning("%s:%d: corner kick with no defender on the field; skipped",
                    frame.source, frame.line)  # fmt: skip
        return None
    return DefendedCorner(
        frame.source, frame.time, defender, attacker, positions, players, situation
    )


def on_the_pitch(positions: Sequence[tuple[float, float]]) -> bool:
    """Every position a number within MAX_COORDINATE of the centre."""
    return all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for xy in positions for v in xy)


def _unusable(frame: ShowFrame, problem: str, skip: bool) -> None:
    """A corner that cannot be used: the log's error naming the frame, or, with `skip`,
    a warning and no corner."""
    if not skip:
        raise LogFormatError(f"{frame.source}:{frame.line}: {problem}"[:300])
    log.warning("%s:%d: corner kick skipped: %s", frame.source, frame.line, problem[:200])


def corner_counts(corner: DefendedCorner, partition: Partition) -> np.ndarray:
    """Block counts of one corner kick, scaled to 11 players (see the module docstring)."""
    if not corner.positions:
        return np.zeros(partition.size)
    counts = partition.counts(corner.positions)
    return counts * (PLAYERS / len(corner.positions))


@dataclass
class _Tally:
    """One team's defended corners so far, and the logs they came from."""

    corners: list[DefendedCorner] = field(default_factory=list)
    logs: list[str] = field(default_factory=list)


def team_from_corners(
    name: str,
    corners: Sequence[DefendedCorner],
    partition: Partition,
    support: int = positions.SUPPORT_POINTS,
    logs: Sequence[str] = (),
) -> TeamDistribution:
    """A team's defence from its corners: the mean block counts over `partition`, and
    the positions pooled and compressed to `support` points."""
    distribution = sum(corner_counts(c, partition) for c in corners) / len(corners)
    compressed = positions.compress_team(
        positions.pooled([c.positions for c in corners], [c.players for c in corners]), support
    )
    return TeamDistribution(
        name,
        len(corners),
        tuple(float(v) for v in distribution),
        tuple(logs),
        tuple((float(x), float(y)) for x, y in compressed.points),
        compressed.error,
    )


def collect(
    paths: Sequence[str | Path],
    partition: Partition,
    support: int | None = None,
    situation: Situation = Situation.CORNER_KICK,
) -> Collection:
    """Read every log (directories: the logs inside) and pool each team's corners (or
    set plays of `situation`).

    A log that cannot be read is reported in `problems` and none of its corners is used;
    the others still are. Teams named in the logs without any defended corner kick are
    reported in `unplaced`. Each team's positions are compressed to `support` points
    (`positions.support_for` the number of teams by default).
    """
    tallies: dict[str, _Tally] = {}
    seen: dict[str, int] = {}
    problems: list[LogProblem] = []
    files = expand_logs(paths)
    read = 0
    for path in files:
        source = str(path)
        names: set[str] = set()
        per_log: dict[str, _Tally] = {}
        try:
            for corner in defended_corners(_named(read_log(path), names), situation=situation):
                per_log.setdefault(corner.defender, _Tally()).corners.append(corner)
        except LogFormatError as exc:
            problems.append(LogProblem(source, str(exc)))
            continue
        read += 1
        for name in names:
            seen[name] = seen.get(name, 0) + 1
        for name, tally in per_log.items():
            pooled = tallies.setdefault(name, _Tally())
            pooled.corners.extend(tally.corners)
            pooled.logs.append(source)
    size = support if support is not None else positions.support_for(len(tallies))
    teams = tuple(
        team_from_corners(name, t.corners, partition, size, t.logs)
        for name, t in sorted(tallies.items())
    )
    unplaced = tuple(
        Unplaced(name, f"{none_defended(situation)} in {count} log{'s' if count > 1 else ''}")
        for name, count in sorted(seen.items())
        if name not in tallies
    )
    return Collection(teams, unplaced, tuple(problems), read)


def none_defended(situation: Situation) -> str:
    """What an unplaced team lacks."""
    if situation == Situation.CORNER_KICK:
        return NO_CORNERS
    return f"no defended {situation} in the attacking half"


def expand_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Files as given, directories replaced by the logs they hold (sorted, recursively)."""
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            files.extend(
                sorted(p for p in path.rglob("*") if p.is_file() and p.name.endswith(LOG_SUFFIXES))
            )
        else:
            files.append(path)
    return files


def _named(events: Iterator[LogEvent], names: set[str]) -> Iterator[LogEvent]:
    for event in events:
        if isinstance(event, TeamChange):
            names.update(name for name in (event.left, event.right) if name is not None)
        yield event
