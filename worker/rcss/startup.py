"""A game's start on the trainer's side: waiting for the players to connect, then for
the server to name both teams (its reply can come cycles late on a busy machine)."""

from __future__ import annotations

import time
from collections.abc import Callable

from cornerfarm.common.errors import GameFailedError
from cornerfarm.worker.rcss.trainer import Trainer


def wait_for_players(
    trainer: Trainer,
    ready: Callable[[dict[str, int]], bool],
    *,
    timeout_s: float,
    health: Callable[[], None],
    what: str,
) -> None:
    """Answer cycles until `ready(players per team)`, or fail after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while True:
        trainer.next_cycle()
        health()
        if ready(trainer.observer.team_counts()):
            trainer.done()
            return
        trainer.done()
        if time.monotonic() > deadline:
            raise GameFailedError(
                f"{what} not connected within {timeout_s:.0f} s; on the field: "
                f"{trainer.observer.team_counts() or 'nobody'}"
            )


TEAM_NAMES_CYCLES = 100
"""Cycles a game waits for the server to name both teams before it fails."""
TEAM_NAMES_EVERY = 10
"""Cycles between two `(team_names)` asked while no reply names both."""


def team_names(
    trainer: Trainer,
    *,
    health: Callable[[], None],
    cycles: int = TEAM_NAMES_CYCLES,
    every: int = TEAM_NAMES_EVERY,
) -> dict[str, str]:
    """Side -> team name, from the server's reply to `(team_names)`, asked again every
    `every` cycles until both sides are named or `cycles` have passed: on a busy machine
    the reply comes cycles later (what `tests/test_rcss_team_names.py` reproduces)."""
    names = trainer.observer.team_names
    for step in range(cycles):
        if step % every == 0:
            trainer.send("(team_names)")
        trainer.done()
        trainer.next_cycle()
        health()
        if "l" in names and "r" in names:
            break
    return names
