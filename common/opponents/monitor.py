"""rcssserver's monitor protocol (text, version 3 and up) as the events of a game log.

A monitor (soccerwindow2, rcssmonitor, or `cornerfarm select --live`) sends
`(dispinit version 4)` to the server's player port and receives, every cycle,

    (show TIME (pm MODE_ID) (tm LEFT RIGHT SCORE_L SCORE_R) ((b) X Y VX VY) ((l 1) ...) ...)

the same player records as a text log's show lines, with the play mode as a number and
the team names inline. `MonitorEvents` turns these into the `rcglog` events a log
gives (a play-mode change and a team change before the frame in which they appear, as
rcssserver writes them to its log), so that `distributions.defended_corners` finds the
corners of a match as it is played. Pure: no socket here.
"""

from __future__ import annotations

import re

from cornerfarm.common.opponents.rcglog import (
    LogEvent,
    LogFormat,
    PlayModeChange,
    ShowFrame,
    TeamChange,
)

PLAY_MODES = (
    "",
    "before_kick_off",
    "time_over",
    "play_on",
    "kick_off_l",
    "kick_off_r",
    "kick_in_l",
    "kick_in_r",
    "free_kick_l",
    "free_kick_r",
    "corner_kick_l",
    "corner_kick_r",
    "goal_kick_l",
    "goal_kick_r",
    "goal_l",
    "goal_r",
    "drop_ball",
    "offside_l",
    "offside_r",
    "penalty_kick_l",
    "penalty_kick_r",
    "first_half_over",
    "pause",
    "human_judge",
    "foul_charge_l",
    "foul_charge_r",
    "foul_push_l",
    "foul_push_r",
    "foul_multiple_attack_l",
    "foul_multiple_attack_r",
    "foul_ballout_l",
    "foul_ballout_r",
    "back_pass_l",
    "back_pass_r",
    "free_kick_fault_l",
    "free_kick_fault_r",
    "catch_fault_l",
    "catch_fault_r",
    "indirect_free_kick_l",
    "indirect_free_kick_r",
    "penalty_setup_l",
    "penalty_setup_r",
    "penalty_ready_l",
    "penalty_ready_r",
    "penalty_taken_l",
    "penalty_taken_r",
    "penalty_miss_l",
    "penalty_miss_r",
    "penalty_score_l",
    "penalty_score_r",
    "illegal_defense_l",
    "illegal_defense_r",
)
"""Play mode names by id: rcssserver's PLAYMODE_STRINGS (src/types.h), in order."""
DISPINIT = b"(dispinit version 4)\x00"
DISPBYE = b"(dispbye)\x00"
_SHOW = re.compile(r"\(show (\d{1,9})(?!\d)")
_PM = re.compile(r"\(pm (\d{1,4})\)")
_TM = re.compile(r"\(tm (\S+) (\S+) (-?\d{1,6}) (-?\d{1,6})(?!\d)")
"""Numbers of a length no match reaches (a 4,300-digit one would not even convert)."""
REORDER_CYCLES = 100
"""A show this many cycles or fewer older than the last came late and is dropped; one
older still is a new match (a restarted server counts from 0 again)."""


class MonitorEvents:
    """Monitor messages in, log events out; see the module docstring."""

    def __init__(self, source: str = "monitor") -> None:
        self.source = source
        self.messages = 0
        self.mode: str | None = None
        self.teams: tuple[str | None, str | None] = (None, None)
        self.time = -1
        self.late = 0
        """Shows dropped because they came after a later one (datagrams reorder)."""

    def feed(self, message: bytes | str) -> list[LogEvent]:
        """The events one message adds (none for an init or board message)."""
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else message
        text = text.rstrip("\x00").strip()
        self.messages += 1
        show = _SHOW.match(text)
        if show is None or not text.endswith(")"):
            return []
        time = int(show.group(1))
        if 0 <= self.time - time <= REORDER_CYCLES and time != self.time:
            self.late += 1
            return []
        self.time = time
        events: list[LogEvent] = []
        teams = _TM.search(text)
        if teams is not None:
            names = tuple(None if n == "null" else n for n in teams.group(1, 2))
            if names != self.teams:
                self.teams = (names[0], names[1])
                score = (int(teams.group(3)), int(teams.group(4)))
                events.append(TeamChange(self.messages, time, *self.teams, *score))
        mode_id = _PM.search(text)
        if mode_id is not None:
            index = int(mode_id.group(1))
            mode = PLAY_MODES[index] if index < len(PLAY_MODES) else f"mode_{index}"
            if mode != self.mode:
                self.mode = mode
                events.append(PlayModeChange(self.messages, time, mode))
        events.append(ShowFrame(self.source, self.messages, time, text, LogFormat.ULG5))
        return events
