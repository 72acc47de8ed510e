"""How a corner is staged: the trainer's commands, with and without the taker at the ball."""

from __future__ import annotations

import pytest

from cornerfarm.worker.rcss.outcomes import Rules
from cornerfarm.worker.rcss.trainer import (
    TAKER_OFFSET,
    CornerPlan,
    corner_ball,
    stage_commands,
    taker_spot,
    taker_unum,
)

HOMES = [(-50.0, 0.0), (45.0, -25.0), (48.0, -28.0), (30.0, 0.0)] + [
    (20.0, 5.0 * i) for i in range(7)
]
"""Goalie first; player 3 stands nearest the top corner, player 2 next."""


def homes(ball):  # type: ignore[no-untyped-def]
    return {"Attack": tuple(HOMES), "Defend": tuple((-x, -y) for x, y in HOMES)}


@pytest.mark.parametrize("y_sign", [-1, 1])
def test_the_taker_is_the_non_goalie_nearest_the_ball(y_sign: int) -> None:
    ball = corner_ball("l", y_sign)
    mirrored = [(x, y * -y_sign) for x, y in HOMES]
    assert taker_unum(mirrored, ball) == 3
    assert taker_unum([(51.0, -33.0), *HOMES[1:]], corner_ball("l", -1)) == 3  # never the goalie


@pytest.mark.parametrize("side", ["l", "r"])
@pytest.mark.parametrize("y_sign", [-1, 1])
def test_the_taker_stands_beside_the_ball_on_the_touchlines_side(side: str, y_sign: int) -> None:
    ball = corner_ball(side, y_sign)
    x, y = taker_spot(ball)
    assert x == ball[0] and abs(y - ball[1]) == pytest.approx(TAKER_OFFSET)
    assert abs(y) > abs(ball[1])  # towards the touchline, as helios-base approaches it


def test_staging_moves_the_taker_only_when_asked() -> None:
    ball = corner_ball("l", -1)
    plain = stage_commands(CornerPlan(1, Rules("Attack"), homes=homes), ball)
    placed = stage_commands(CornerPlan(1, Rules("Attack"), homes=homes, taker="Attack"), ball)
    changed = [(a, b) for a, b in zip(plain, placed, strict=True) if a != b]
    assert len(changed) == 1
    assert changed[0][0].startswith("(move (player Attack 3) 48.00 -28.00")
    x, y = taker_spot(ball)
    assert changed[0][1].startswith(f"(move (player Attack 3) {x:.2f} {y:.2f} 90.0")
