"""The trainer: a UDP offline coach that stages set plays and hands each cycle to a judge.

In synch mode the server sends the trainer its `see_global` and referee messages, then
`(think)`, and waits for `(done)`: the trainer answers every cycle, after sending the
commands that stage the next corner. `Observer` turns the stream of messages into one
`Cycle` per `(think)`; it is shared with the transcript replay, so that what a recorded
game is judged to be is what the live trainer judged.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import IO

from cornerfarm.common.errors import GameFailedError, InvalidInputError
from cornerfarm.worker.rcss import protocol as p
from cornerfarm.worker.rcss.outcomes import RESTAGE, CornerWatch, Cycle, Rules, Verdict, play_mode

Point = tuple[float, float]
THINK_TIMEOUT_S = 10.0
"""Seconds without a `(think)` after which the server counts as hung."""
CKICK_MARGIN = 1.0
MAX_ERRORS = 64


@dataclass
class Observer:
    """Collects the messages of one cycle; `add` returns the Cycle when `(think)` closes it."""

    step: int = 0
    see: p.SeeGlobal | None = None
    """The latest see_global (who is on the field)."""
    seen: bool = False
    """A see_global came in this cycle: a cycle is judged only on its own."""
    unseen: int = 0
    """Cycles closed without a see_global of their own (judged on the referee alone)."""
    modes: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    """The server's (error ...) replies and datagrams that did not parse: the first
    MAX_ERRORS kept, all counted in `error_count`."""
    error_count: int = 0
    server_params: dict[str, float | str] = field(default_factory=dict)
    team_names: dict[str, str] = field(default_factory=dict)
    """Side ('l'/'r') -> team name, from the reply to `(team_names)`."""

    def add(self, message: p.Message) -> Cycle | None:
        if isinstance(message, p.SeeGlobal):
            self.see = message
            self.seen = True
        elif isinstance(message, p.Referee):
            mode = play_mode(message.mode)
            if mode is not None:
                self.modes.append(mode)
        elif isinstance(message, p.Error):
            self.error(message.reason)
        elif isinstance(message, p.Ok) and message.command == "team_names":
            for item in message.args:
                if isinstance(item, tuple) and len(item) == 3 and item[0] == "team":
                    self.team_names[str(item[1])] = str(item[2])
        elif isinstance(message, p.Params) and message.kind == "server_param":
            self.server_params.update(message.values)
        elif isinstance(message, p.Think):
            self.step += 1
            see = self.see if self.seen else None
            self.unseen += see is None
            self.seen = False
            cycle = Cycle(
                step=self.step,
                ball=see.ball if see else None,
                players=see.players if see else (),
                modes=tuple(self.modes),
            )
            self.modes.clear()
            return cycle
        return None

    def error(self, text: str) -> None:
        self.error_count += 1
        if len(self.errors) < MAX_ERRORS:
            self.errors.append(text[:80])

    def team_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for player in self.see.players if self.see else ():
            counts[player.team] = counts.get(player.team, 0) + 1
        return counts


class Trainer:
    """The UDP link to the server's coach port; records a transcript when given a file."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        transcript: IO[str] | None = None,
        think_timeout_s: float = THINK_TIMEOUT_S,
    ) -> None:
        self.host = host
        self.port = port
        self.observer = Observer()
        self.transcript = transcript
        self.think_timeout_s = think_timeout_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, 0))
        self._addr: tuple[str, int] | None = None
        self.deadline = math.inf
        """No wait for a cycle goes past this (monotonic): the game's time limit."""
        self.past_deadline = "the game's time limit is over"

    def close(self) -> None:
        self._sock.close()

    def connect(self, timeout_s: float) -> None:
        """`(init (version 16))` until `(init ok)`; later commands go where the reply came from."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._sock.sendto(p.cmd_init().encode() + b"\0", (self.host, self.port))
            self._record(">", p.cmd_init())
            self._sock.settimeout(0.2)
            try:
                data, addr = self._sock.recvfrom(65536)
            except (TimeoutError, ConnectionRefusedError):
                continue
            text = data.decode("latin-1")
            self._record("<", text)
            if isinstance(p.parse_message(text), p.InitOk):
                self._addr = addr
                # From now on only the server's datagrams are read (a team's program on
                # this host could otherwise send the trainer a goal), and a server that
                # dies is seen at once: the kernel answers for it, "connection refused".
                self._sock.connect(addr)
                self.send("(eye on)")
                self.send("(ear on)")
                return
        raise GameFailedError(
            f"rcssserver on {self.host}:{self.port} did not answer the trainer's init "
            f"within {timeout_s:.0f} s"
        )

    def send(self, command: str) -> None:
        assert self._addr is not None, "send before connect"
        try:
            self._sock.send(command.encode() + b"\0")
        except OSError as exc:  # the game's check of its programs then says why
            raise GameFailedError(f"rcssserver on port {self.port} went away: {exc}") from exc
        self._record(">", command)

    def next_cycle(self, timeout_s: float | None = None) -> Cycle:
        """Read until `(think)`; the caller sends its commands and then `done()`."""
        wait = self.think_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + wait
        while True:
            now = time.monotonic()
            if now >= self.deadline:
                raise GameFailedError(self.past_deadline)
            left = min(deadline, self.deadline) - now
            if left <= 0:
                raise GameFailedError(
                    f"rcssserver on port {self.port} sent no (think) for "
                    f"{wait:.1f} s at trainer step {self.observer.step}"
                )
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:  # connection refused: nobody listens there any more
                raise GameFailedError(f"rcssserver on port {self.port} went away: {exc}") from exc
            text = data.decode("latin-1")
            self._record("<", text)
            try:
                message = p.parse_message(text)
            except InvalidInputError:
                self.observer.error(f"unparsed: {text}")
                continue
            cycle = self.observer.add(message)
            if cycle is not None:
                return cycle

    def done(self) -> None:
        self.send("(done)")

    def note(self, text: str) -> None:
        if self.transcript is not None:
            self.transcript.write(f"# {text}\n")

    def _record(self, direction: str, text: str) -> None:
        if self.transcript is not None:
            self.transcript.write(f"{direction} {text.rstrip(chr(0)).strip()}\n")


# -- staging -----------------------------------------------------------------------


HomeFn = Callable[[Point], dict[str, tuple[Point, ...]]]
"""Ball position -> team name -> the 11 home positions (global coordinates)."""


@dataclass(frozen=True)
class CornerPlan:
    corners: int
    rules: Rules
    corner_sides: tuple[int, ...] = (-1, 1)
    """Sign of the corner's y, cycled corner by corner (-1 is the top of the field)."""
    homes: HomeFn | None = None
    max_restages: int = 10
    taker: str | None = None
    """With homes: the attacking team, whose corner taker is put at the ball (see
    `taker_spot`); None leaves it at its home to walk there."""
    spots: tuple[Point, ...] = ()
    """Set plays other than corners: the ball's places in the attackers' frame (attacking
    x = +52.5), cycled set play by set play; none: the referee's corners."""


@dataclass(frozen=True)
class GameRecord:
    verdicts: tuple[Verdict, ...]
    restaged: tuple[Verdict, ...]
    steps: int
    errors: int = 0
    """What the server refused and what did not parse (the result's provenance says so)."""
    error_kinds: tuple[str, ...] = ()
    unseen: int = 0


def corner_ball(side: str, y_sign: int, margin: float = CKICK_MARGIN) -> Point:
    """Where the referee itself puts the ball for a corner of the team playing on `side`."""
    x = 52.5 - margin
    return (x if side == "l" else -x, y_sign * (34.0 - margin))


def set_play_ball(plan: CornerPlan, index: int) -> Point:
    """Where the `index`-th set play of `plan` is staged, in the field's coordinates."""
    if not plan.spots:
        return corner_ball(plan.rules.side, plan.corner_sides[index % len(plan.corner_sides)])
    x, y = plan.spots[index % len(plan.spots)]
    return (x, y) if plan.rules.side == "l" else (-x, -y)


def stage_commands(plan: CornerPlan, ball: Point) -> list[str]:
    """Reset, ball to its spot, players home, then the mode (the referee clears 9.15 m)."""
    commands = ["(recover)", p.cmd_move_ball(*ball)]
    if plan.homes is not None:
        for team, positions in plan.homes(ball).items():
            taker = taker_unum(positions, ball) if team == plan.taker else None
            for unum, (x, y) in enumerate(positions, start=1):
                if unum == taker:
                    x, y = taker_spot(ball)
                body = math.degrees(math.atan2(ball[1] - y, ball[0] - x))
                commands.append(p.cmd_move_player(team, unum, x, y, body))
    commands.append(p.cmd_change_mode(plan.rules.staged))
    return commands


TAKER_OFFSET = 0.4
"""Metres from the ball, towards the touchline, where helios-base's Bhv_GoToPlacedBall
stops (within player size + ball size + 0.08 of it, seeing it at 90 degrees)."""


def taker_unum(homes: Sequence[Point], ball: Point) -> int:
    """The corner taker helios-base picks (Bhv_SetPlay::is_kicker): the player, goalie
    (1) aside, whose home position is nearest the ball."""
    return min(
        range(2, len(homes) + 1),
        key=lambda u: (homes[u - 1][0] - ball[0]) ** 2 + (homes[u - 1][1] - ball[1]) ** 2,
    )


def taker_spot(ball: Point) -> Point:
    """Where the taker stands to kick: beside the ball on the touchline's side (corners
    and kick-ins), or behind it, on the side of its own goal (free kicks)."""
    if abs(ball[1]) >= 30.0:
        return (ball[0], ball[1] + math.copysign(TAKER_OFFSET, ball[1]))
    return (ball[0] - math.copysign(TAKER_OFFSET, ball[0]), ball[1])


def rules_from_server(rules: Rules, params: dict[str, float | str]) -> Rules:
    """`rules` with the geometry this server announced in its server_param. A value out of
    its range (a ball that never slows, a goal of no width, NaN) fails the game: no
    corner could be judged on it."""

    def num(name: str, default: float, low: float, high: float) -> float:
        value = params.get(name, default)
        value = float(value) if isinstance(value, int | float) else default
        if not low < value < high:  # NaN too
            raise GameFailedError(
                f"rcssserver announced {name} {value}, outside ({low:g}, {high:g}): "
                "its corners cannot be judged"
            )
        return value

    touch = 1.5 * (
        num("kickable_margin", 0.7, 0.0, 10.0)
        + num("player_size", 0.3, 0.0, 10.0)
        + num("ball_size", 0.085, 0.0, 10.0)
    )
    return replace(
        rules,
        touch_radius=touch,
        goal_half_width=num("goal_width", 14.02, 0.0, 68.0) / 2.0,
        ball_decay=num("ball_decay", 0.94, 0.0, 1.0),
    )


def play_corners(
    trainer: Trainer,
    plan: CornerPlan,
    *,
    health: Callable[[Cycle], None],
) -> GameRecord:
    """Stage `plan.corners` corners one after another and judge each; restage unkicked ones."""
    verdicts: list[Verdict] = []
    restaged: list[Verdict] = []
    cycle = trainer.next_cycle()
    watch = _stage(trainer, plan, len(verdicts), cycle.step)
    while True:
        trainer.done()
        cycle = trainer.next_cycle()
        health(cycle)
        verdict = watch.feed(cycle)
        if verdict is None:
            continue
        trainer.note(f"verdict {verdict.outcome} {verdict.reason}")
        if verdict.outcome == RESTAGE:
            restaged.append(verdict)
            if len(restaged) > plan.max_restages:
                trainer.done()
                raise GameFailedError(
                    f"{len(restaged)} corners had to be staged again (last: {verdict.reason}); "
                    f"the limit is {plan.max_restages}"
                )
        else:
            verdicts.append(verdict)
            if len(verdicts) == plan.corners:
                seen = trainer.observer
                kinds = tuple(sorted(set(seen.errors))[:8])
                return GameRecord(
                    tuple(verdicts), tuple(restaged), cycle.step, seen.error_count, kinds,
                    seen.unseen,
                )  # fmt: skip
        watch = _stage(trainer, plan, len(verdicts), cycle.step)


def _stage(trainer: Trainer, plan: CornerPlan, index: int, step: int) -> CornerWatch:
    trainer.note(f"stage {index + 1} at step {step}")
    for command in stage_commands(plan, set_play_ball(plan, index)):
        trainer.send(command)
    return CornerWatch(plan.rules, staged_step=step)


def end_game(trainer: Trainer, server_exited: Callable[[], bool], timeout_s: float) -> None:
    """`(change_mode time_over)`, then answer cycles until the server has gone."""
    trainer.send(p.cmd_change_mode("time_over"))
    trainer.done()
    trainer.deadline = math.inf  # the game is played: its end has a bound of its own
    deadline = time.monotonic() + timeout_s
    while not server_exited() and time.monotonic() < deadline:
        try:
            trainer.next_cycle(timeout_s=0.1)
            trainer.done()
        except GameFailedError:  # the server stops its cycles, and its socket, as it ends
            time.sleep(0.01)


# -- replay -------------------------------------------------------------------------


def replay(lines: Iterable[str], rules: Rules) -> list[Verdict]:
    """Judge a recorded transcript (`< ` received, `> ` sent) as the live trainer did.

    A set play starts at the cycle where the trainer sent its `(change_mode MODE_X)`, MODE
    being `rules.staged_mode`.
    """
    observer = Observer()
    watch: CornerWatch | None = None
    verdicts: list[Verdict] = []
    judged_rules: Rules | None = None
    for raw in lines:
        line = raw.rstrip("\n")
        if line.startswith("< "):
            cycle = observer.add(p.parse_message(line[2:]))
            if cycle is not None and watch is not None:
                verdict = watch.feed(cycle)
                if verdict is not None:
                    verdicts.append(verdict)
                    watch = None
        elif line.startswith("> ") and line[2:] == p.cmd_change_mode(rules.staged):
            if judged_rules is None:
                judged_rules = rules_from_server(rules, observer.server_params)
            watch = CornerWatch(judged_rules, staged_step=observer.step)
    return verdicts
