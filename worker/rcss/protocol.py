"""The offline coach (trainer) protocol of rcssserver, version 16: lines in, frozen values out.

Every datagram the server sends the trainer is one s-expression. `parse_message` turns it
into one of the values below, or `Other` for the many heads the trainer ignores, and
raises InvalidInputError only for text that is not an s-expression at all. The command
builders at the end are the only place the trainer's outgoing syntax is spelled.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from cornerfarm.common.errors import InvalidInputError

VERSION = 16
"""The protocol version the trainer announces in `(init (version 16))`."""

_TOKEN = re.compile(r'\s*(?:(\()|(\))|"((?:[^"\\]|\\.)*)"|([^\s()"]+))')

Sexp = str | tuple["Sexp", ...]


class Quoted(str):
    """An atom that came in double quotes (team names, say messages)."""


MAX_DEPTH = 32
"""rcssserver nests a few levels; deeper is not its message (and would exhaust recursion)."""


def parse_sexp(text: str) -> Sexp:
    """The nested tuples of one s-expression; atoms stay strings, quoted ones `Quoted`."""
    stack: list[list[Sexp]] = [[]]
    pos = 0
    text = text.rstrip("\x00 \n\r\t")
    while pos < len(text):
        match = _TOKEN.match(text, pos)
        if match is None:
            if text[pos:].strip() == "":
                break
            raise InvalidInputError(f"bad s-expression at {pos}: {text[pos : pos + 40]!r}")
        pos = match.end()
        opened, closed, quoted, atom = match.groups()
        if opened:
            if len(stack) > MAX_DEPTH:
                raise InvalidInputError(f"nested deeper than {MAX_DEPTH} at {pos}")
            stack.append([])
        elif closed:
            if len(stack) == 1:
                raise InvalidInputError(f"unbalanced ')' at {pos} in {text[:60]!r}")
            done = tuple(stack.pop())
            stack[-1].append(done)
        elif quoted is not None:
            stack[-1].append(Quoted(quoted))
        elif atom is not None:
            stack[-1].append(atom)
    if len(stack) != 1 or len(stack[0]) != 1:
        raise InvalidInputError(f"expected one whole s-expression, got {text[:60]!r}")
    return stack[0][0]


@dataclass(frozen=True)
class Ball:
    x: float
    y: float
    vx: float
    vy: float


@dataclass(frozen=True)
class Player:
    """One player as see_global shows it; `kicked`/`tackled`/`fouled` are this cycle's flags."""

    team: str
    unum: int
    goalie: bool
    x: float
    y: float
    vx: float
    vy: float
    body: float
    neck: float
    kicked: bool = False
    tackled: bool = False
    fouled: bool = False
    card: str = ""
    """'y' or 'r' when the player holds a yellow or red card."""


@dataclass(frozen=True)
class SeeGlobal:
    time: int
    ball: Ball | None
    players: tuple[Player, ...]


@dataclass(frozen=True)
class Referee:
    """`(hear referee T MODE)`: the play mode the referee (or the trainer) set at T."""

    time: int
    mode: str


@dataclass(frozen=True)
class Hear:
    """Something said by a player or coach; the trainer ignores it."""

    time: int
    sender: str
    message: str


@dataclass(frozen=True)
class Think:
    """Synch mode: the server waits for `(done)`."""


@dataclass(frozen=True)
class InitOk:
    pass


@dataclass(frozen=True)
class Ok:
    command: str
    args: tuple[Sexp, ...] = ()


@dataclass(frozen=True)
class Error:
    reason: str


@dataclass(frozen=True)
class Params:
    """`(server_param ...)` or `(player_param ...)`: name -> number or string."""

    kind: str
    values: dict[str, float | str] = field(default_factory=dict)


@dataclass(frozen=True)
class Other:
    head: str


Message = SeeGlobal | Referee | Hear | Think | InitOk | Ok | Error | Params | Other


def parse_message(text: str) -> Message:
    """The value of one server datagram (its text, NUL terminator allowed); whatever the
    datagram holds, InvalidInputError is the only error (a value of the wrong kind or
    too few of them included), so that the trainer skips it and says so."""
    try:
        return _message(text)
    except InvalidInputError:
        raise
    except (ValueError, TypeError, IndexError) as exc:
        raise InvalidInputError(f"cannot read {text[:60]!r}: {exc}") from None


def _message(text: str) -> Message:
    stripped = text.rstrip("\x00 \n\r\t")
    if stripped == "(think)":
        return Think()
    sexp = parse_sexp(stripped)
    if not isinstance(sexp, tuple) or not sexp or not isinstance(sexp[0], str):
        raise InvalidInputError(f"expected (HEAD ...), got {stripped[:60]!r}")
    head, args = sexp[0], sexp[1:]
    if head == "see_global":
        return _see_global(args)
    if head == "hear":
        return _hear(args)
    if head == "init":
        return InitOk() if args[:1] == ("ok",) else Error(_flat(args))
    if head == "ok":
        if not args or not isinstance(args[0], str):
            raise InvalidInputError(f"(ok ...) without a command name: {stripped[:60]!r}")
        return Ok(args[0], tuple(args[1:]))
    if head == "error":
        return Error(_flat(args))
    if head in ("server_param", "player_param"):
        return Params(head, _param_values(args))
    return Other(head)


def _see_global(args: tuple[Sexp, ...]) -> SeeGlobal:
    if not args or not isinstance(args[0], str):
        raise InvalidInputError("see_global without a time")
    time = int(args[0])
    ball: Ball | None = None
    players: list[Player] = []
    for obj in args[1:]:
        if not isinstance(obj, tuple) or not obj or not isinstance(obj[0], tuple):
            raise InvalidInputError(f"see_global object should be ((name) values), got {obj!r}")
        name, values = obj[0], obj[1:]
        if name[:1] == ("b",):
            ball = Ball(*(_num(v) for v in values[:4]))
        elif name[:1] == ("p",):
            players.append(_player(name, values))
    return SeeGlobal(time, ball, tuple(players))


def _player(name: tuple[Sexp, ...], values: tuple[Sexp, ...]) -> Player:
    if len(name) < 3 or len(values) < 6:
        raise InvalidInputError(f"player object too short: {name!r} {values!r}")
    flags = {v for v in values[6:] if isinstance(v, str) and v.isalpha()}
    x, y, vx, vy, body, neck = (_num(v) for v in values[:6])
    return Player(
        team=str(name[1]),
        unum=int(str(name[2])),
        goalie="goalie" in name[3:],
        x=x,
        y=y,
        vx=vx,
        vy=vy,
        body=body,
        neck=neck,
        kicked="k" in flags,
        tackled="t" in flags,
        fouled="f" in flags,
        card="r" if "r" in flags else "y" if "y" in flags else "",
    )


def _hear(args: tuple[Sexp, ...]) -> Message:
    # The trainer hears the referee as (hear referee T MODE) and players as
    # (hear T (p "TEAM" UNUM) "MSG") or (hear T online_coach_left "MSG").
    if len(args) >= 3 and args[0] == "referee":
        return Referee(int(str(args[1])), str(args[2]))
    if len(args) >= 2 and isinstance(args[0], str) and args[0].lstrip("-").isdigit():
        return Hear(int(args[0]), _flat(args[1:2]), _flat(args[2:]))
    return Hear(-1, _flat(args[:1]), _flat(args[1:]))


def _param_values(args: tuple[Sexp, ...]) -> dict[str, float | str]:
    values: dict[str, float | str] = {}
    for item in args:
        if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            raw = item[1]
            try:
                values[item[0]] = float(raw) if isinstance(raw, str) else _flat((raw,))
            except ValueError:
                values[item[0]] = str(raw)
    return values


def _num(value: Sexp) -> float:
    if not isinstance(value, str):
        raise InvalidInputError(f"expected a number, got {value!r}")
    try:
        return float(value)
    except ValueError as exc:
        raise InvalidInputError(f"expected a number, got {value!r}") from exc


def _flat(items: tuple[Sexp, ...]) -> str:
    return " ".join(f"({_flat(i)})" if isinstance(i, tuple) else str(i) for i in items)


# -- commands --------------------------------------------------------------------------


def cmd_init() -> str:
    return f"(init (version {VERSION}))"


def cmd_move_ball(x: float, y: float) -> str:
    return f"(move (ball) {x:.2f} {y:.2f})"


def cmd_move_player(team: str, unum: int, x: float, y: float, body: float) -> str:
    return f"(move (player {team} {unum}) {x:.2f} {y:.2f} {body:.1f} 0 0)"


def cmd_change_mode(mode: str) -> str:
    return f"(change_mode {mode})"
