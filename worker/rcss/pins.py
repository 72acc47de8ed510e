"""What a real game is played with, by content: the server's version line, each team's
programs and each formation's files (`common/campaign/pins.py` names the items).

The same programs installed at another path are the same programs: a team's hash covers
the contents of the files its launch commands name, in the order they name them, and no
path; a formation's covers its formation files by their helios-base names. A game's
provenance reports these, and `cornerfarm pins` prints them for a campaign.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.rcss_spec import PLACEHOLDERS, expand
from cornerfarm.worker.rcss import settings as cfg
from cornerfarm.worker.rcss.settings import Params, TeamSpec

FileHash = Callable[[Path], str]


def program_files(team: TeamSpec, params: Params, env: Mapping[str, str]) -> list[Path]:
    """The files the team's player and coach commands name: each command's program (found
    on PATH as the game would) and every other word that is a file (a config file, a
    script given to an interpreter). Placeholders the game fills in (ports, the
    formation directory) name no file."""
    values = {**{k: "{" + k + "}" for k in PLACEHOLDERS}, **params.vars, **team.vars}
    files = []
    for template in (team.player, team.coach):
        if not template:
            continue
        argv = expand(template, values)
        program = shutil.which(argv[0], path=env.get("PATH", os.defpath)) or argv[0]
        for word in (program, *argv[1:]):
            if "{" not in word and Path(word).is_file():
                files.append(Path(word))
    return files


def programs_hash(
    team: TeamSpec, params: Params, env: Mapping[str, str], file_hash: FileHash
) -> str:
    digest = hashlib.sha256()
    for path in program_files(team, params, env):
        digest.update(file_hash(path).encode() + b"\0")
    return digest.hexdigest()


def formation_hash(team: TeamSpec, file_hash: FileHash) -> str:
    """Over the team's formation files by name: its own directory, or its base directory
    with its one formation file in place of the file of its role (what the game lays out)."""
    digest = hashlib.sha256()
    for name in cfg.HELIOS_FORMATION_FILES:
        if team.formation_dir is not None:
            path = team.formation_dir / name
        elif team.formation_file is not None and name == team.formation_role:
            path = team.formation_file
        else:
            assert team.base_formation_dir is not None
            path = team.base_formation_dir / name
        if path.is_file():
            digest.update(name.encode() + b"\0" + file_hash(path).encode())
    return digest.hexdigest()


def game_pins(
    server: str,
    params: Params,
    teams: Mapping[str, TeamSpec],
    env: Mapping[str, str],
    file_hash: FileHash,
) -> dict[str, str]:
    """item -> value for a game of these teams (name -> spec): what its result reports."""
    out = {pins.SERVER: server}
    for name, team in teams.items():
        out[pins.item(pins.PROGRAMS, name)] = programs_hash(team, params, env, file_hash)
        out[pins.item(pins.FORMATION, name)] = formation_hash(team, file_hash)
    return out
