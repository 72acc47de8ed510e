"""Finding a real rcssserver and helios-base team for the tests that need them.

rcssserver: CORNERFARM_RCSSSERVER or `rcssserver` on PATH. helios-base: CORNERFARM_HELIOS_DIR,
the directory with sample_player, sample_coach, player.conf, coach.conf and formations-dt
(helios-base's build/bin). Formations: CORNERFARM_HELIOS_FORMATIONS (default ../shared/helios
beside the repository), else helios-base's own formations-dt for every team.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from cornerfarm.common.messages import Job

PLAYER = (
    "{helios}/sample_player --player-config {helios}/player.conf "
    "--config_dir {formation_dir} -h {host} -p {port} -t {team} {goalie_flag}"
)
COACH = (
    "{helios}/sample_coach --coach-config {helios}/coach.conf -h {host} -p {olcoach_port} -t {team}"
)


def find_rcss() -> tuple[dict[str, Any] | None, str]:
    """(backend params for helios-base teams, "") or (None, why the tests must skip)."""
    server = os.environ.get("CORNERFARM_RCSSSERVER") or shutil.which("rcssserver")
    if not server or not Path(server).is_file():
        return None, "no rcssserver (set CORNERFARM_RCSSSERVER or put it on PATH)"
    helios = os.environ.get("CORNERFARM_HELIOS_DIR")
    if not helios:
        return None, "no helios-base team (set CORNERFARM_HELIOS_DIR to its build/bin)"
    absent = [
        n
        for n in ("sample_player", "sample_coach", "player.conf", "coach.conf")
        if not (Path(helios) / n).is_file()
    ]
    if absent:
        return None, f"CORNERFARM_HELIOS_DIR={helios} lacks {', '.join(absent)}"
    params = {"rcssserver": server, "vars": {"helios": helios}, "player": PLAYER, "coach": COACH}
    return params, ""


def formation_dirs() -> tuple[Path, Path]:
    """(our formation dir, an opponent's) from the shared data, else helios-base's own."""
    root = Path(
        os.environ.get(
            "CORNERFARM_HELIOS_FORMATIONS",
            Path(__file__).resolve().parents[2] / "shared" / "helios",
        )
    )
    ours, theirs = root / "formations" / "F1", root / "opponents" / "HighA"
    if ours.is_dir() and theirs.is_dir():
        return ours, theirs
    base = Path(os.environ["CORNERFARM_HELIOS_DIR"]) / "formations-dt"
    return base, base


def job(params: dict[str, Any], corners: int, **overrides: Any) -> Job:
    ours, theirs = formation_dirs()
    fields: dict[str, Any] = {
        "job_id": "rcss-test",
        "attempt": 1,
        "campaign": "rcss-test",
        "cluster": "c1",
        "formation": "F1",
        "opponent": "HighA",
        "seed": 3,
        "corner_kicks": corners,
        "success": ["goal", "shot_on_target"],
        "backend": "rcss",
        "lease_s": 120.0,
        "formation_spec": {"name": "F1", "team": "Attack", "formation_dir": str(ours)},
        "opponent_spec": {"name": "HighA", "formation_dir": str(theirs)},
        "params": params,
    }
    fields.update(overrides)
    return Job(**fields)


def processes_in(directory: Path) -> list[int]:
    """Pids of live processes working in `directory` or below (a game's processes)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if Path(os.readlink(entry / "cwd")).is_relative_to(directory.resolve()):
                state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    found.append(int(entry.name))
        except OSError:
            continue
    return found


def campaign_file(
    directory: Path,
    params: dict[str, Any],
    bus: dict[str, Any],
    *,
    name: str,
    corners: int,
    block_games: int,
    max_games: int,
    seed: int = 5,
) -> Path:
    """A campaign of real games: F1 and a copy of it against HighA, one cluster, written
    to DIRECTORY/campaign.yaml with its store beside it."""
    import yaml

    ours, theirs = formation_dirs()
    body = {
        "campaign": name,
        "seed": seed,
        "backend": {"name": "rcss", "params": params},
        "games": {"corner_kicks": corners, "success": ["goal", "shot_on_target"]},
        "decision": {
            "rule": "paper",
            "allocation": "blocks",
            "block_games": block_games,
            "max_games": max_games,
        },
        "bus": bus,
        "store": {"path": str(directory / "farm.db")},
        "formations": [
            {"name": "F1", "team": "Attack", "formation_dir": str(ours)},
            {"name": "F1copy", "team": "Attack", "formation_dir": str(ours)},
        ],
        "opponents": [{"name": "HighA", "cluster": "c1", "formation_dir": str(theirs)}],
    }
    path = directory / "campaign.yaml"
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path
