"""The rcss backend's settings: `backend.params` and the team entries of a campaign.

The shapes of these entries are the job specification's (`common/campaign/rcss_spec.py`,
which the campaign loader checks); here they are resolved on the worker, with $ENV
expanded and defaults filled in. Whether a machine can run a game is `missing()`'s
question, asked on the worker.

backend.params keys (all optional):
  rcssserver        path or name of the server binary (env CORNERFARM_RCSSSERVER wins)
  host              address the teams and the trainer use (127.0.0.1)
  player, coach     default launch templates of a team entry
  vars              extra placeholders for the templates; values expand $ENV variables
  env               extra environment of every game process; values expand $ENV variables
  base_formation_dir  where a team's other formation files come from for `formation_file`
  move_players_home   move all 22 to their formation's home positions before each kick (true)
  taker_at_ball     also put the corner taker (the attacker whose home is nearest the
                    ball, as helios-base picks it) at the spot it walks to (false)
  corner_side       alternate | top | bottom (alternate)
  game_log, text_log, transcript   keep the gzipped .rcg / .rcl / the trainer's transcript
  time_limit_s      wall time limit of one game (30 + 2 s per corner)
  connect_timeout_s seconds for 11 + 11 players to connect (60)
  think_timeout_s   seconds without a server cycle before the server counts as hung (10)
  max_restages      corners staged again (never kicked) before the game fails (10)
  port_base         first player port tried (16000)
  half_time_s       rcssserver half time in seconds (3000)
  server_options    {server::NAME: value} passed to rcssserver as is
  rules             {touch_cycles, capture_grace, capture_distance, kick_timeout,
                     play_timeout, shot_min_speed, shot_max_x}: how a corner is judged
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from cornerfarm.common.campaign.rcss_spec import (  # noqa: F401 (the backend's API)
    CORNER_SIDES,
    HELIOS_FORMATION_FILES,
    OUR_HOME_FILE,
    PARAM_KEYS,
    RULE_KEYS,
    TEAM_KEYS,
    THEIR_HOME_FILE,
    check_params,
    check_spec,
    check_team,
)
from cornerfarm.common.errors import ConfigError
from cornerfarm.common.situations import KINDS, Situation
from cornerfarm.worker.rcss import server
from cornerfarm.worker.rcss.outcomes import Outcome, Rules

ENV_SERVER = "CORNERFARM_RCSSSERVER"
DEFAULT_SERVER = "rcssserver"


@dataclass(frozen=True)
class TeamSpec:
    """One team entry of the campaign (a formation or an opponent), resolved."""

    label: str
    team: str
    """The name the team plays under (at most 15 characters, no spaces)."""
    player: str
    coach: str
    goalie_flag: str
    formation_dir: Path | None
    formation_file: Path | None
    formation_role: str
    base_formation_dir: Path | None
    home_formation: str
    vars: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Params:
    rcssserver: str = DEFAULT_SERVER
    host: str = "127.0.0.1"
    player: str = ""
    coach: str = ""
    vars: dict[str, str] = field(default_factory=dict)
    env: dict[str, str] = field(default_factory=dict)
    base_formation_dir: str = ""
    move_players_home: bool = True
    taker_at_ball: bool = False
    corner_side: str = "alternate"
    game_log: bool = False
    text_log: bool = False
    transcript: bool = False
    time_limit_s: float = 0.0
    """0: 30 s plus 2 s per corner."""
    connect_timeout_s: float = 60.0
    think_timeout_s: float = 10.0
    max_restages: int = 10
    port_base: int = 16000
    half_time_s: int = server.HALF_TIME_S
    server_options: dict[str, str] = field(default_factory=dict)
    rules: dict[str, float] = field(default_factory=dict)

    def time_limit(self, corners: int) -> float:
        return self.time_limit_s or 30.0 + 2.0 * corners

    def corner_signs(self) -> tuple[int, ...]:
        return CORNER_SIDES[self.corner_side]

    def judge(
        self,
        attackers: str,
        side: str = "l",
        situation: Situation = Situation.CORNER_KICK,
        success: Iterable[str] = (),
    ) -> Rules:
        """How this campaign's set plays of `situation` are judged; a kick-in whose success
        counts box_possession is judged for it."""
        known = {f.name for f in fields(Rules)}
        return Rules(
            attackers=attackers,
            side=side,
            staged_mode=str(situation),
            box_control=Outcome.BOX_POSSESSION in set(success),
            **{k: v for k, v in self.rules.items() if k in known},
        )


ENV_SHIPPED = "CORNERFARM_SHIPPED"
"""Set-play formation files shipped with cornerfarm (examples/formations/): a campaign
says `${CORNERFARM_SHIPPED}/corner/near.conf` and each worker finds its own copy."""


def shipped_formations() -> Path:
    """Where this installation keeps the shipped formation files."""
    return Path(str(resources.files("cornerfarm.examples").joinpath("formations")))


def expand_vars(value: object) -> str:
    """`value` with $VARIABLES expanded from the environment; CORNERFARM_SHIPPED, unless
    set, is this installation's shipped formations."""
    text = str(value)
    if ENV_SHIPPED not in os.environ:
        shipped = str(shipped_formations())
        text = text.replace(f"${{{ENV_SHIPPED}}}", shipped).replace(f"${ENV_SHIPPED}", shipped)
    return os.path.expandvars(text)


def resolve_params(raw: dict[str, Any]) -> Params:
    """Params from `backend.params` (checked), with $ENV expanded and CORNERFARM_RCSSSERVER."""
    problems = check_params(raw)
    if problems:
        raise ConfigError(problems)
    values = dict(raw)
    values["vars"] = {k: expand_vars(v) for k, v in raw.get("vars", {}).items()}
    values["env"] = {k: expand_vars(v) for k, v in raw.get("env", {}).items()}
    values["server_options"] = {str(k): str(v) for k, v in raw.get("server_options", {}).items()}
    values["rcssserver"] = os.environ.get(ENV_SERVER) or raw.get("rcssserver", DEFAULT_SERVER)
    return Params(**values)


def resolve_team(
    kind: str,
    raw: dict[str, Any],
    params: Params,
    situation: Situation = Situation.CORNER_KICK,
) -> TeamSpec:
    """A TeamSpec from a formation/opponent entry, with the params' defaults filled in;
    its home positions are those of the file helios-base reads in `situation`."""
    problems = check_team(kind, raw)
    if problems:
        raise ConfigError(problems)
    label = str(raw.get("name", kind))
    player = raw.get("player") or params.player
    if not player:
        raise ConfigError(
            f"{kind} {label}: no player launch template (set {kind}.player or "
            f"backend.params.player)"
        )

    def path(key: str) -> Path | None:
        value = raw.get(key) or (params.base_formation_dir if key == "base_formation_dir" else "")
        return Path(expand_vars(value)).expanduser() if value else None

    ours = kind == "formation"
    return TeamSpec(
        label=label,
        team=str(raw.get("team", label)),
        player=player,
        coach=raw.get("coach", params.coach),
        goalie_flag=raw.get("goalie_flag", "-g"),
        formation_dir=path("formation_dir"),
        formation_file=path("formation_file"),
        formation_role=raw.get("formation_role", OUR_HOME_FILE if ours else THEIR_HOME_FILE),
        base_formation_dir=path("base_formation_dir"),
        home_formation=raw.get("home_formation", KINDS[situation].role(ours)),
        vars={k: expand_vars(v) for k, v in raw.get("vars", {}).items()},
    )
