"""The rcss backend's job specification: the shape of `backend.params` and team entries.

Both sides need it: the campaign loader checks a campaign's entries with `check_spec`
(shape only: types, names, placeholders, because a campaign is read where the binaries
need not be), and a worker expands the same launch templates. Whether a machine can run
a game is the worker's question (`RcssBackend.missing`).
"""

from __future__ import annotations

import shlex
from collections.abc import Iterable, Mapping
from typing import Any

from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.spec import BackendSpec, unknown_kind
from cornerfarm.common.errors import ConfigError
from cornerfarm.common.situations import KINDS, Situation

PLACEHOLDERS = (
    "host",
    "port",
    "coach_port",
    "olcoach_port",
    "team",
    "formation_dir",
    "goalie_flag",
    "unum",
    "workdir",
)
"""Placeholders every launch template may use; campaign `vars` add more."""
OUR_HOME_FILE = KINDS[Situation.CORNER_KICK].our_role
"""helios-base uses this formation for our corner kicks (and kick-ins)."""
THEIR_HOME_FILE = KINDS[Situation.CORNER_KICK].their_role
"""helios-base uses this formation to defend the opponent's set plays, corners included."""
HELIOS_FORMATION_FILES = (
    "before-kick-off.conf",
    "defense-formation.conf",
    "goal-kick-opp.conf",
    "goal-kick-our.conf",
    "goalie-catch-opp.conf",
    "goalie-catch-our.conf",
    "goalie-formation.conf",
    "indirect-freekick-opp-formation.conf",
    "indirect-freekick-our-formation.conf",
    "kickin-our-formation.conf",
    "normal-formation.conf",
    "offense-formation.conf",
    "setplay-opp-formation.conf",
    "setplay-our-formation.conf",
)
"""The files a helios-base `--config_dir` must hold (it reads all 14 at start-up)."""

PARAM_KEYS = {
    "rcssserver": str,
    "host": str,
    "player": str,
    "coach": str,
    "vars": dict,
    "env": dict,
    "base_formation_dir": str,
    "move_players_home": bool,
    "taker_at_ball": bool,
    "corner_side": str,
    "game_log": bool,
    "text_log": bool,
    "transcript": bool,
    "time_limit_s": (int, float),
    "connect_timeout_s": (int, float),
    "think_timeout_s": (int, float),
    "max_restages": int,
    "port_base": int,
    "half_time_s": int,
    "server_options": dict,
    "rules": dict,
}
TEAM_KEYS = {
    "name": str,
    "cluster": str,
    "team": str,
    "formation_dir": str,
    "formation_file": str,
    "formation_role": str,
    "base_formation_dir": str,
    "home_formation": str,
    "player": str,
    "coach": str,
    "goalie_flag": str,
    "vars": dict,
}
RULE_KEYS = {
    "touch_cycles",
    "capture_grace",
    "capture_distance",
    "kick_timeout",
    "play_timeout",
    "shot_min_speed",
    "shot_max_x",
}
OUTCOMES = (
    "goal",
    "shot_on_target",
    "captured",
    "out",
    "foul",
    "offside",
    "timeout",
    "box_possession",
)
"""What a real set play ends as (the trainer's `Outcome`s): the names `games.success` may
use with this backend, and the only ones a result's outcome counts may hold
(box_possession: kick-ins only, `worker/rcss/outcomes.py`)."""
CORNER_SIDES = {"alternate": (-1, 1), "top": (-1,), "bottom": (1,)}


def expand(template: str, values: Mapping[str, object]) -> list[str]:
    """The argument vector of `template` with its placeholders filled in."""
    try:
        tokens = shlex.split(template)
    except ValueError as exc:
        raise ConfigError(f"launch template {template!r} does not split: {exc}") from exc
    argv = []
    for token in tokens:
        try:
            value = token.format_map(values)
        except KeyError as exc:
            known = ", ".join("{" + k + "}" for k in values)
            raise ConfigError(
                f"launch template {template!r} uses unknown placeholder {{{exc.args[0]}}}; "
                f"known: {known}"
            ) from exc
        except (ValueError, IndexError) as exc:
            raise ConfigError(f"launch template {template!r}: bad placeholder: {exc}") from exc
        if value != "":
            argv.append(value)
    if not argv:
        raise ConfigError(f"launch template {template!r} expands to an empty command")
    return argv


def check_spec(kind: str, spec: dict[str, Any]) -> list[str]:
    """Problems with one campaign entry of real games (`BackendSpec.check`)."""
    if kind == "params":
        return check_params(spec)
    if kind in ("formation", "opponent"):
        return check_team(kind, spec)
    return unknown_kind(kind)


def _check_types(where: str, spec: dict[str, Any], keys: dict[str, Any]) -> list[str]:
    if not isinstance(spec, dict):
        return [f"{where}: expected a mapping, got {type(spec).__name__}"]
    problems = []
    for key, value in spec.items():
        if key not in keys:
            problems.append(f"{where}: unknown key {key!r}; known: {', '.join(sorted(keys))}")
        elif not isinstance(value, keys[key]) or (
            isinstance(value, bool) and keys[key] is not bool
        ):
            expected = getattr(keys[key], "__name__", "number")
            problems.append(f"{where}.{key}: expected {expected}, got {value!r}")
    return problems


def check_params(spec: dict[str, Any]) -> list[str]:
    problems = _check_types("backend.params", spec, PARAM_KEYS)
    if problems:
        return problems
    side = spec.get("corner_side", "alternate")
    if side not in CORNER_SIDES:
        problems.append(
            f"backend.params.corner_side: expected one of {', '.join(CORNER_SIDES)}, got {side!r}"
        )
    for key in ("time_limit_s", "connect_timeout_s", "think_timeout_s"):
        if key in spec and spec[key] <= 0:
            problems.append(f"backend.params.{key}: expected a positive number, got {spec[key]}")
    if "port_base" in spec and not 1024 <= spec["port_base"] <= 65000:
        problems.append(f"backend.params.port_base: expected 1024..65000, got {spec['port_base']}")
    for key in spec.get("rules", {}):
        if key not in RULE_KEYS:
            problems.append(
                f"backend.params.rules: unknown key {key!r}; known: {', '.join(sorted(RULE_KEYS))}"
            )
    vars_ = {**spec.get("vars", {})}
    for key in ("player", "coach"):
        if spec.get(key):
            problems += _check_template(f"backend.params.{key}", spec[key], vars_)
    return problems


def check_team(kind: str, spec: dict[str, Any]) -> list[str]:
    where = f"{kind} {spec.get('name', '?')!s}" if isinstance(spec, dict) else kind
    problems = _check_types(where, spec, TEAM_KEYS)
    if problems:
        return problems
    if "formation_dir" in spec and "formation_file" in spec:
        problems.append(f"{where}: give formation_dir or formation_file, not both")
    if "formation_dir" not in spec and "formation_file" not in spec:
        problems.append(
            f"{where}: needs formation_dir (a helios-base formation directory) "
            f"or formation_file (one formation file)"
        )
    team = spec.get("team", spec.get("name", ""))
    if team and (len(team) > 15 or not team.replace("_", "").replace("-", "").isalnum()):
        problems.append(
            f"{where}.team: a team name has at most 15 letters, digits, '_' or '-', got {team!r}"
        )
    role = spec.get("formation_role")
    if role is not None and role not in HELIOS_FORMATION_FILES:
        problems.append(
            f"{where}.formation_role: expected one of the helios-base file names "
            f"({', '.join(HELIOS_FORMATION_FILES)}), got {role!r}"
        )
    for key in ("player", "coach"):
        if spec.get(key):
            problems += _check_template(f"{where}.{key}", spec[key], spec.get("vars", {}))
    return problems


def _check_template(where: str, template: str, vars_: dict[str, Any]) -> list[str]:
    values = {name: "x" for name in (*PLACEHOLDERS, *vars_)}
    try:
        expand(template, values)
    except ConfigError as exc:
        return [f"{where}: {p}" for p in exc.problems]
    return []


def _items(formation: str, opponent: str) -> tuple[str, ...]:
    return (
        pins.SERVER,
        pins.item(pins.PROGRAMS, formation),
        pins.item(pins.PROGRAMS, opponent),
        pins.item(pins.FORMATION, formation),
        pins.item(pins.FORMATION, opponent),
    )


def _known(formations: Iterable[str], opponents: Iterable[str]) -> set[str]:
    names = [*formations, *opponents]
    return {pins.SERVER} | {
        pins.item(kind, n) for kind in (pins.PROGRAMS, pins.FORMATION) for n in names
    }


SPEC = BackendSpec(
    check=check_spec,
    outcomes=lambda success: frozenset(OUTCOMES),
    pin_items=_items,
    known_pins=_known,
    job_params=lambda params, true_rates, formation: dict(params),
    needs_true_rates=False,
    kicks_independent=lambda params: False,  # a real game's players are drawn per game
)
