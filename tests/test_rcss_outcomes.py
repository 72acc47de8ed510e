"""What became of a corner: the judge on made-up cycles and on real recorded games."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from cornerfarm.common.errors import GameFailedError
from cornerfarm.worker.rcss import protocol as p
from cornerfarm.worker.rcss.outcomes import RESTAGE, CornerWatch, Cycle, Rules, play_mode
from cornerfarm.worker.rcss.protocol import Ball, Player
from cornerfarm.worker.rcss.trainer import MAX_ERRORS, Observer, replay, rules_from_server

FIXTURES = Path(__file__).parent / "fixtures" / "rcss"
RULES = Rules(attackers="A", side="l", capture_grace=10, kick_timeout=50, play_timeout=40)
BALL = Ball(51.5, -33.0, 0.0, 0.0)


def player(team: str, unum: int, x: float, y: float, *, kicked: bool = False) -> Player:
    return Player(team, unum, unum == 1, x, y, 0.0, 0.0, 0.0, 0.0, kicked=kicked)


def judge(cycles: list[Cycle], rules: Rules = RULES) -> tuple[str, int] | None:
    """(outcome, step) of the first verdict, feeding the cycles in order."""
    watch = CornerWatch(rules, staged_step=0)
    for cycle in cycles:
        verdict = watch.feed(cycle)
        if verdict is not None:
            return verdict.outcome, verdict.end_step
    return None


def kicked_then(*later: tuple[str, ...], ball: Ball = BALL, players=()) -> list[Cycle]:
    """Staged at 0, kicked at 3, then one cycle per entry of `later` (its play modes)."""
    cycles = [
        Cycle(1, ball, (), ("corner_kick_l",)),
        Cycle(2, ball),
        Cycle(3, ball, (), ("play_on",)),
    ]
    return cycles + [Cycle(4 + i, ball, players, modes) for i, modes in enumerate(later)]


FAR = (player("A", 9, 45.0, 0.0), player("D", 2, 30.0, 10.0))


@pytest.mark.parametrize(
    ("cycles", "expected"),
    [
        (kicked_then((), ("goal_l",)), ("goal", 5)),
        (kicked_then(("goalie_catch_ball_r", "free_kick_r")), ("captured", 4)),
        (kicked_then(("goal_kick_r",)), ("out", 4)),
        (kicked_then((), ("kick_in_l",)), ("out", 5)),
        (kicked_then(("corner_kick_l",)), ("out", 4)),
        (kicked_then(("foul_charge_l",)), ("foul", 4)),
        (kicked_then(("foul_charge_r",)), ("foul", 4)),
        (kicked_then(("back_pass_r",)), ("foul", 4)),
        (kicked_then(("offside_l",)), ("offside", 4)),
        (kicked_then(("drop_ball",)), ("timeout", 4)),
        (kicked_then(*[()] * 41, players=FAR), ("timeout", 44)),
        (kicked_then(*[()] * 39, players=FAR), None),
        (
            [Cycle(1, BALL, (), ("corner_kick_l",)), Cycle(2, BALL, (), ("foul_charge_r",))],
            (RESTAGE, 2),
        ),
        ([Cycle(1, BALL, (), ("corner_kick_l", "drop_ball"))], (RESTAGE, 1)),
        ([Cycle(i, BALL) for i in range(1, 52)], (RESTAGE, 51)),
    ],
)
def test_play_modes_decide_the_corner(cycles: list[Cycle], expected) -> None:
    assert judge(cycles) == expected


def near_ball(steps: int, then: tuple[str, ...] = ()) -> list[Cycle]:
    """A defender stands on the ball from step 4 on for `steps` cycles, then `then`."""
    on_ball = (player("D", 4, 40.0, 0.2), player("A", 9, 45.0, 5.0))
    ball = Ball(40.0, 0.0, 0.1, 0.0)
    return kicked_then(*[()] * steps, ("play_on", *then), ball=ball, players=on_ball)


@pytest.mark.parametrize(
    ("cycles", "expected"),
    [
        (near_ball(20), ("captured", 15)),  # touched at 5 (2nd cycle close), grace 10
        (near_ball(1), None),  # one cycle close is not a touch
        (near_ball(3, ("goal_l",)), ("goal", 7)),  # a deflected goal within the grace
        (near_ball(3, ("goal_kick_r",)), ("captured", 7)),  # touched, then out: captured
    ],
)
def test_a_defender_touch_becomes_a_capture_after_the_grace(cycles, expected) -> None:
    assert judge(cycles) == expected


def test_a_cleared_ball_ends_a_capture_before_the_grace_when_asked() -> None:
    """capture_distance: the touched ball 12.5 m from the goal's centre ends it at once."""
    far = Rules(attackers="A", side="l", capture_distance=12.0)
    assert judge(near_ball(20), far) == ("captured", 5)  # the touch, at (40, 0)
    assert judge(near_ball(20), Rules(attackers="A", side="l", capture_distance=13.0)) == (
        "captured",
        15,
    )  # 12.5 m is not 13: the grace as before
    assert judge(near_ball(20)) == ("captured", 15)  # off by default
    right = Rules(attackers="A", side="r", capture_distance=12.0)
    mirrored = [
        Cycle(
            c.step,
            Ball(-c.ball.x, -c.ball.y, -c.ball.vx, -c.ball.vy) if c.ball else None,
            tuple(player(q.team, q.unum, -q.x, -q.y) for q in c.players),
            tuple(m.replace("_l", "_r") if m.startswith("corner") else m for m in c.modes),
        )
        for c in near_ball(20)
    ]
    assert judge(mirrored, right) == ("captured", 5)


def shot(vx: float, vy: float, x: float = 48.0, then: str = "goalie_catch_ball_r") -> list[Cycle]:
    shooter = (player("A", 9, x - 1.0, 0.0, kicked=True),)
    return kicked_then((), (then,), ball=Ball(x, 0.0, vx, vy), players=shooter)


@pytest.mark.parametrize(
    ("cycles", "expected"),
    [
        (shot(2.5, 0.2), ("shot_on_target", 5)),  # saved: still a shot on target
        (shot(2.5, 0.2, then="goal_l"), ("goal", 5)),  # a goal outranks its shot
        (shot(1.0, 2.0), ("captured", 5)),  # wide: crosses the line at y = 9
        (shot(1.2, 0.0), ("captured", 5)),  # too slow to count as a shot
        (shot(2.5, 0.0, x=51.5), ("captured", 5)),  # from the goal line: a dribble
        (shot(0.15, 0.0, x=40.0), ("captured", 5)),  # never reaches the line
        (shot(2.5, 0.2, then="goal_kick_r"), ("shot_on_target", 5)),
    ],
)
def test_shots_on_target(cycles, expected) -> None:
    assert judge(cycles) == expected


def test_right_side_attack_is_mirrored() -> None:
    rules = Rules(attackers="A", side="r", kick_timeout=50, play_timeout=40)
    ball = Ball(-48.0, 0.0, -2.5, -0.2)
    cycles = [
        Cycle(1, ball, (), ("corner_kick_r",)),
        Cycle(2, ball, (), ("play_on",)),
        Cycle(3, ball, (player("A", 9, -47.0, 0.0, kicked=True),)),
        Cycle(4, ball, (), ("goalie_catch_ball_l",)),
    ]
    assert judge(cycles, rules) == ("shot_on_target", 4)
    assert judge([Cycle(1, ball, (), ("corner_kick_r", "play_on", "goal_r"))], rules) == (
        "goal",
        1,
    )


@pytest.mark.parametrize(
    ("message", "mode"),
    [
        ("goal_l_12", "goal_l"),
        ("goal_r_1", "goal_r"),
        ("goalie_catch_ball_r", "goalie_catch_ball_r"),
        ("corner_kick_l", "corner_kick_l"),
        ("yellow_card_l_7", None),
        ("time_up", None),
        ("half_time", None),
    ],
)
def test_referee_messages_that_are_play_modes(message: str, mode: str | None) -> None:
    assert play_mode(message) == mode


@pytest.mark.parametrize("name", ["corners_high_line.log.gz", "corners_man_marking.log.gz"])
def test_recorded_games_replay_to_the_verdicts_the_live_trainer_gave(name: str) -> None:
    with gzip.open(FIXTURES / name, "rt") as f:
        lines = f.read().splitlines()
    recorded = [line.split()[2] for line in lines if line.startswith("# verdict")]
    verdicts = replay(lines, Rules(attackers="Attack"))
    assert [v.outcome for v in verdicts] == recorded
    assert len(recorded) >= 4


def test_the_recorded_goal_is_a_goal_the_referee_called() -> None:
    with gzip.open(FIXTURES / "corners_high_line.log.gz", "rt") as f:
        lines = f.read().splitlines()
    verdicts = replay(lines, Rules(attackers="Attack"))
    goals = [v for v in verdicts if v.outcome == "goal"]
    assert len(goals) == 1 and goals[0].reason == "goal_l"
    assert sum(1 for ln in lines if ln.startswith("< (hear referee") and "goal_l_" in ln) == 1
    # the kick comes 15-25 cycles after staging when the players start at home
    assert all(
        v.kick_step is not None and 10 <= v.kick_step - v.staged_step <= 35 for v in verdicts
    )


def test_a_cycle_is_judged_on_its_own_see_global_and_errors_are_kept_and_counted() -> None:
    """A lost see_global must not replay the last one (its kicks and sightings would
    count twice); what the server refused is counted, the first few kept."""
    observer = Observer()
    observer.add(p.parse_message("(see_global 1 ((b) 51.5 -33 0 0))"))
    first = observer.add(p.Think())
    again = observer.add(p.Think())
    assert first is not None and first.ball is not None
    assert again is not None and again.ball is None and again.players == ()
    assert observer.unseen == 1 and observer.see is not None  # who is on the field: kept
    for i in range(MAX_ERRORS + 10):
        observer.add(p.parse_message(f"(error illegal_command_{i})"))
    assert observer.error_count == MAX_ERRORS + 10 and len(observer.errors) == MAX_ERRORS


@pytest.mark.parametrize(
    ("name", "value"),
    [("ball_decay", 1.0), ("ball_decay", 0.0), ("goal_width", float("nan")),
     ("kickable_margin", float("inf")), ("player_size", -1.0)],
)  # fmt: skip
def test_server_geometry_out_of_range_fails_the_game_naming_it(name: str, value: float) -> None:
    rules = Rules(side="l", attackers="A")
    assert rules_from_server(rules, {"ball_decay": 0.94, "goal_width": 14.02}).ball_decay == 0.94
    with pytest.raises(GameFailedError, match=f"announced {name} "):
        rules_from_server(rules, {name: value})
