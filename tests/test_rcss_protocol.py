"""The trainer's parsing of server lines recorded from a real rcssserver 19 (fixtures/rcss)."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.worker.rcss import protocol as p

FIXTURES = Path(__file__).parent / "fixtures" / "rcss"


def recorded(head: str) -> str:
    """The first recorded server line that starts with `head`."""
    for line in (FIXTURES / "messages.log").read_text().splitlines():
        if line.startswith("< " + head):
            return line[2:]
    raise AssertionError(f"no recorded line starts with {head!r}")


@pytest.mark.parametrize(
    ("head", "expected"),
    [
        ("(init ok)", p.InitOk()),
        ("(think)", p.Think()),
        ("(ok eye on)", p.Ok("eye", ("on",))),
        ("(ok change_mode)", p.Ok("change_mode")),
        ("(ok move)", p.Ok("move")),
        ("(ok recover)", p.Ok("recover")),
        ("(ok check_ball", p.Ok("check_ball", ("0", "in_field"))),
        ("(ok team_names)", p.Ok("team_names")),
        ("(error unknown_command)", p.Error("unknown_command")),
        ("(error illegal_mode)", p.Error("illegal_mode")),
        ("(hear referee", p.Referee(158, "goal_l_1")),
        ('(hear 1 (p "Attack" 2)', p.Hear(1, "(p Attack 2)", "wQepfwo>s9")),
    ],
)
def test_recorded_lines_parse_to_their_values(head: str, expected: p.Message) -> None:
    assert p.parse_message(recorded(head)) == expected


def test_team_names_reply_names_both_sides() -> None:
    message = p.parse_message(recorded("(ok team_names (team"))
    assert message == p.Ok("team_names", (("team", "l", "Attack"), ("team", "r", "HighA")))


def test_see_global_with_22_players_and_flags() -> None:
    see = p.parse_message(recorded("(see_global 24"))
    assert isinstance(see, p.SeeGlobal)
    assert see.time == 24
    assert see.ball == p.Ball(51.4293, -30.3658, -0.0664892, 2.47616)
    assert len(see.players) == 22
    assert {pl.team for pl in see.players} == {"Attack", "HighA"}
    goalies = [(pl.team, pl.unum) for pl in see.players if pl.goalie]
    assert goalies == [("Attack", 1), ("HighA", 1)]
    taker = next(pl for pl in see.players if pl.team == "Attack" and pl.unum == 9)
    assert taker.kicked and not taker.tackled
    assert sum(pl.kicked for pl in see.players) == 1


def test_see_global_before_anyone_connects_has_only_the_ball() -> None:
    see = p.parse_message(recorded("(see_global 0"))
    assert see == p.SeeGlobal(0, p.Ball(0.0, 0.0, 0.0, 0.0), ())


def test_server_param_gives_the_corner_geometry() -> None:
    with gzip.open(FIXTURES / "corners_high_line.log.gz", "rt") as f:
        line = next(ln for ln in f if ln.startswith("< (server_param"))
    message = p.parse_message(line[2:])
    assert isinstance(message, p.Params)
    assert message.kind == "server_param"
    assert message.values["ckick_margin"] == 1.0
    assert message.values["goal_width"] == 14.02
    assert message.values["kickable_margin"] == 0.7


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("(see_global 3 ((b) 1 2 3 4)", "one whole"),
        ("(ok))", "unbalanced"),
        ("(see_global 3 ((b) 1 x 3 4))", "number"),
        ("()", "HEAD"),
        ("(ok)", "command"),
        ("(see_global x)", "cannot read"),
        ("(see_global 5 ((b) 1 2))", "cannot read"),
        ("(hear referee x goal_l)", "cannot read"),
        ('(see_global 5 ((p "A" x) 1 2 3 4 5 6))', "cannot read"),
        ("(hear \u00b2 (p A 1) hi)", "cannot read"),
        ("(error " + "(" * 5000 + ")" * 5000 + ")", "nested deeper"),
    ],
)
def test_broken_lines_raise_invalid_input(text: str, problem: str) -> None:
    with pytest.raises(InvalidInputError, match=problem):
        p.parse_message(text)


def test_nul_terminator_and_quoted_spaces() -> None:
    assert p.parse_message("(think)\x00") == p.Think()
    assert p.parse_sexp('(hear 5 (p "A B" 3) "x (y)")') == ("hear", "5", ("p", "A B", "3"), "x (y)")


@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (p.cmd_init(), "(init (version 16))"),
        (p.cmd_move_ball(51.5, -33.0), "(move (ball) 51.50 -33.00)"),
        (
            p.cmd_move_player("Attack", 9, 50.5, -31.6, 12.0),
            "(move (player Attack 9) 50.50 -31.60 12.0 0 0)",
        ),
        (p.cmd_change_mode("corner_kick_l"), "(change_mode corner_kick_l)"),
    ],
)
def test_commands_are_spelled_as_the_server_accepts(command: str, expected: str) -> None:
    assert command == expected
