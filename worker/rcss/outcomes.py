"""What became of one staged set play, decided one cycle at a time from what the trainer saw.

`CornerWatch` is pure: the trainer feeds it a `Cycle` (the see_global of that cycle and
the play modes the referee announced since the last one) and it answers None while the
set play is still on, or a `Verdict`: one of OUTCOMES, or RESTAGE for a set play that
was never kicked (a foul or a drop ball before the kick), which must not count. Corner
kicks, free kicks and kick-ins are judged alike; a kick-in may also end in
BOX_POSSESSION (`Rules.box_control`).

Coordinates are turned so that the attackers always attack the goal at x = +52.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.situations import PENALTY_AREA_HALF_WIDTH, PENALTY_AREA_X
from cornerfarm.worker.rcss.protocol import Ball, Player


class Outcome(StrEnum):
    GOAL = "goal"
    SHOT_ON_TARGET = "shot_on_target"
    CAPTURED = "captured"
    """The defence touched, tackled or caught the ball (and kept it for the grace period)."""
    OUT = "out"
    FOUL = "foul"
    OFFSIDE = "offside"
    TIMEOUT = "timeout"
    BOX_POSSESSION = "box_possession"
    """(With Rules.box_control) an attacker controlled the ball in the penalty area before
    any defender touched it: what a kick-in can achieve."""


OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome)
RESTAGE = "restage"
"""Verdict for a corner that was never kicked: stage it again, count nothing."""

_MODE_NAMES = (
    "before_kick_off time_over play_on kick_off_l kick_off_r kick_in_l kick_in_r "
    "free_kick_l free_kick_r corner_kick_l corner_kick_r goal_kick_l goal_kick_r goal_l goal_r "
    "drop_ball offside_l offside_r penalty_kick_l penalty_kick_r first_half_over pause "
    "human_judge foul_charge_l foul_charge_r foul_push_l foul_push_r foul_multiple_attack_l "
    "foul_multiple_attack_r foul_ballout_l foul_ballout_r back_pass_l back_pass_r "
    "free_kick_fault_l free_kick_fault_r catch_fault_l catch_fault_r indirect_free_kick_l "
    "indirect_free_kick_r illegal_defense_l illegal_defense_r goalie_catch_ball_l "
    "goalie_catch_ball_r"
)
PLAY_MODES = frozenset(_MODE_NAMES.split())
"""rcssserver's play modes (the referee also announces cards and time, which are not)."""

_FOULS = (
    "foul_charge",
    "foul_push",
    "foul_multiple_attack",
    "foul_ballout",
    "back_pass",
    "free_kick_fault",
    "catch_fault",
    "indirect_free_kick",
    "free_kick",
    "penalty_kick",
    "illegal_defense",
)


def play_mode(message: str) -> str | None:
    """The play mode a referee message announces (`goal_l_2` -> `goal_l`), else None."""
    for side in ("l", "r"):
        if message.startswith(f"goal_{side}_") and message[7:].isdigit():
            return f"goal_{side}"
    return message if message in PLAY_MODES else None


@dataclass(frozen=True)
class Rules:
    """How a corner is judged; defaults are rcssserver's and the measured helios-base ones."""

    attackers: str
    """The attacking team's name as see_global spells it."""
    side: str = "l"
    """The attackers' side: 'l' (corner_kick_l, attacking x = +52.5) or 'r'."""
    touch_radius: float = 1.5 * (0.7 + 0.3 + 0.085)
    """A defender this close (1.5 x (kickable margin + player size + ball size)) touches."""
    touch_cycles: int = 2
    capture_grace: int = 10
    """Cycles after the first defender touch before calling it captured (deflected goals)."""
    capture_distance: float = math.inf
    """After a defender touch, call it captured at once when the ball is this far (m) from
    the goal's centre, grace or not (off by default: `benchmarks/bench_capture.py`)."""
    kick_timeout: int = 200
    """Cycles from staging to the kick before the corner is staged again."""
    play_timeout: int = 150
    """Cycles from the kick to a resolution before calling a time-out."""
    shot_min_speed: float = 1.5
    shot_max_x: float = 51.0
    """A shot is kicked from x < this (excludes dribbles along the goal line)."""
    goal_half_width: float = 7.01
    ball_decay: float = 0.94
    goal_line_x: float = 52.5
    staged_mode: str = "corner_kick"
    """The set play staged (its play mode without the side): corner_kick, free_kick,
    indirect_free_kick or kick_in."""
    box_control: bool = False
    """Judge BOX_POSSESSION: an attacker within kickable distance of the ball (touch_radius
    / 1.5) for touch_cycles cycles, the ball in the penalty area, no defender touch yet."""
    box_x: float = PENALTY_AREA_X
    box_half_width: float = PENALTY_AREA_HALF_WIDTH

    def __post_init__(self) -> None:
        if self.side not in ("l", "r"):
            raise InvalidInputError(f"attacking side should be 'l' or 'r', got {self.side!r}")

    @property
    def staged(self) -> str:
        """The play mode the trainer stages: the set play's, for the attackers' side."""
        return f"{self.staged_mode}_{self.side}"

    @property
    def defender_side(self) -> str:
        return "r" if self.side == "l" else "l"


@dataclass(frozen=True)
class Cycle:
    """One simulation step as the trainer saw it."""

    step: int
    """The trainer's own step count (one per `(think)`): game time stops in set plays."""
    ball: Ball | None
    players: tuple[Player, ...] = ()
    modes: tuple[str, ...] = ()
    """Play modes announced since the previous step, in order (already `play_mode`-ed)."""


@dataclass(frozen=True)
class Verdict:
    outcome: str
    """One of OUTCOMES, or RESTAGE."""
    reason: str
    staged_step: int
    kick_step: int | None
    end_step: int


@dataclass
class CornerWatch:
    """Follows one staged corner until its verdict."""

    rules: Rules
    staged_step: int
    kick_step: int | None = None
    touch_step: int | None = None
    shot_step: int | None = None
    _near: dict[int, int] = field(default_factory=dict)
    _held: dict[int, int] = field(default_factory=dict)
    box_step: int | None = None

    def feed(self, cycle: Cycle) -> Verdict | None:
        for mode in cycle.modes:
            verdict = self._on_mode(mode, cycle.step)
            if verdict is not None:
                return verdict
        if self.kick_step is None:
            if cycle.step - self.staged_step > self.rules.kick_timeout:
                return self._verdict(RESTAGE, "no kick in time", cycle.step)
            return None
        if cycle.ball is not None:
            self._watch_ball(cycle)
        if self.box_step is not None and self.touch_step is None:
            return self._verdict(Outcome.BOX_POSSESSION, "attacker holds it in the box", cycle.step)
        if self.touch_step is not None and cycle.step - self.touch_step >= self.rules.capture_grace:
            return self._verdict(Outcome.CAPTURED, "defender touch", cycle.step)
        if self.touch_step is not None and self._cleared(cycle.ball):
            return self._verdict(Outcome.CAPTURED, "defender touch, ball cleared", cycle.step)
        if cycle.step - self.kick_step > self.rules.play_timeout:
            return self._end(Outcome.TIMEOUT, "still in play", cycle.step)
        return None

    def _on_mode(self, mode: str, step: int) -> Verdict | None:
        att, dfn = self.rules.side, self.rules.defender_side
        if self.kick_step is None:
            if mode == "play_on":
                self.kick_step = step
            elif mode != self.rules.staged:
                return self._verdict(RESTAGE, f"{mode} before the kick", step)
            return None
        if mode == f"goal_{att}":
            return self._verdict(Outcome.GOAL, mode, step)
        if mode in (f"goal_{dfn}", f"goalie_catch_ball_{dfn}"):
            return self._end(Outcome.CAPTURED, mode, step)
        if mode == f"offside_{att}":
            return self._end(Outcome.OFFSIDE, mode, step)
        if mode.startswith(_FOULS):
            return self._end(Outcome.FOUL, mode, step)
        if mode.startswith(("goal_kick", "kick_in", "corner_kick")):
            return self._end(Outcome.OUT, mode, step)
        if mode in ("drop_ball", "time_over"):
            return self._end(Outcome.TIMEOUT, mode, step)
        return None

    def _watch_ball(self, cycle: Cycle) -> None:
        assert cycle.ball is not None
        sign = 1.0 if self.rules.side == "l" else -1.0
        bx, by = sign * cycle.ball.x, sign * cycle.ball.y
        bvx, bvy = sign * cycle.ball.vx, sign * cycle.ball.vy
        for p in cycle.players:
            d = math.hypot(sign * p.x - bx, sign * p.y - by)
            if p.team == self.rules.attackers:
                if p.kicked and self.shot_step is None and self._on_target(bx, by, bvx, bvy):
                    self.shot_step = cycle.step
                if self.rules.box_control:
                    self._box(p.unum, d, bx, by, cycle.step)
                continue
            flagged = (p.kicked or p.tackled) and d <= self.rules.touch_radius + 3.0
            near = self._near.get(p.unum, 0) + 1 if d <= self.rules.touch_radius else 0
            self._near[p.unum] = near
            if self.touch_step is None and (flagged or near >= self.rules.touch_cycles):
                self.touch_step = cycle.step

    def _box(self, unum: int, d: float, bx: float, by: float, step: int) -> None:
        r = self.rules
        inside = bx >= r.box_x and abs(by) <= r.box_half_width and bx <= r.goal_line_x
        held = inside and d <= r.touch_radius / 1.5 and self.touch_step is None
        self._held[unum] = self._held.get(unum, 0) + 1 if held else 0
        if self.box_step is None and self._held[unum] >= r.touch_cycles:
            self.box_step = step

    def _cleared(self, ball: Ball | None) -> bool:
        if ball is None or not math.isfinite(self.rules.capture_distance):
            return False
        sign = 1.0 if self.rules.side == "l" else -1.0
        away = math.hypot(self.rules.goal_line_x - sign * ball.x, sign * ball.y)
        return away >= self.rules.capture_distance

    def _on_target(self, x: float, y: float, vx: float, vy: float) -> bool:
        r = self.rules
        if x >= r.shot_max_x or vx <= 0.0 or math.hypot(vx, vy) < r.shot_min_speed:
            return False
        reach = math.hypot(vx, vy) / (1.0 - r.ball_decay)
        along = (r.goal_line_x - x) / vx * math.hypot(vx, vy)
        if along > reach:
            return False
        return abs(y + vy / vx * (r.goal_line_x - x)) <= r.goal_half_width

    def _end(self, outcome: Outcome, reason: str, step: int) -> Verdict:
        """A non-goal end: a shot on target seen earlier outranks it, a touch makes it a capture."""
        if self.shot_step is not None:
            return self._verdict(Outcome.SHOT_ON_TARGET, f"shot, then {reason}", step)
        if self.touch_step is not None and outcome in (Outcome.OUT, Outcome.TIMEOUT):
            return self._verdict(Outcome.CAPTURED, f"defender touch, then {reason}", step)
        return self._verdict(outcome, reason, step)

    def _verdict(self, outcome: Outcome | str, reason: str, step: int) -> Verdict:
        name = outcome.value if isinstance(outcome, Outcome) else outcome
        return Verdict(name, reason, self.staged_step, self.kick_step, step)
