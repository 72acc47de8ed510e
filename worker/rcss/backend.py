"""Backend `rcss`: one real corner-kick-only game per job, rcssserver plus two teams.

The backend says what this machine lacks (`missing`, `check_job`) before any game, and
`play()` runs one `game.Game`: it leases a port triple, starts the server and the teams
(ours first so that it plays on the left, goalie first, coaches last), stages the job's
corner kicks through the trainer, and counts what became of them.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from cornerfarm.common.campaign.model import Backend, Campaign
from cornerfarm.common.errors import BackendError, ConfigError, InvalidInputError
from cornerfarm.common.messages import Job
from cornerfarm.worker.backends.base import GameOutcome
from cornerfarm.worker.rcss import settings as cfg
from cornerfarm.worker.rcss.formations import read_formation
from cornerfarm.worker.rcss.game import Game
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from cornerfarm.worker.rcss.pins import game_pins
from cornerfarm.worker.rcss.server import server_version
from cornerfarm.worker.rcss.settings import Params, TeamSpec, check_spec  # noqa: F401 (API)
from cornerfarm.worker.rcss.slots import campaign_slots
from cornerfarm.worker.rcss.teams import PLACEHOLDERS, expand, program_problem, unset_variable


class RcssBackend:
    """Corner-kick-only games on a real rcssserver (see settings.py for the keys)."""

    name = Backend.RCSS

    def __init__(self) -> None:
        self._versions: dict[str, str] = {}
        self._hashes: dict[tuple[str, int, int], str] = {}

    def version(self) -> str:
        """The version of the server this backend last ran (or would run by default)."""
        if self._versions:
            return list(self._versions.values())[-1]
        binary = os.environ.get(cfg.ENV_SERVER) or cfg.DEFAULT_SERVER
        try:
            return self.server_version(binary, None)
        except BackendError:
            return "rcssserver (not found)"

    def server_version(self, binary: str, env: dict[str, str] | None) -> str:
        if binary not in self._versions:
            self._versions[binary] = f"rcssserver {server_version(binary, env)}"
        return self._versions[binary]

    def auto_slots(self, campaign: Campaign | None) -> int:
        """Measured from a probe game of the campaign's (worker/rcss/slots.py)."""
        return campaign_slots(campaign, self.play)

    def missing(self, params: dict[str, Any]) -> list[str]:
        """What this machine lacks: the server (that it runs) and the default launch programs."""
        try:
            p = cfg.resolve_params(params)
        except ConfigError as exc:
            return exc.problems
        env = {**os.environ, **p.env}
        problems = []
        problem = program_problem([p.rcssserver], env)
        if problem is not None:
            problems.append(f"rcssserver: {problem} (install it or set {cfg.ENV_SERVER})")
        else:
            try:
                self.server_version(p.rcssserver, env)
            except BackendError as exc:
                problems.append(str(exc))
        for key in ("player", "coach"):
            template = getattr(p, key)
            if template:
                problems += _template_problems(f"backend.params.{key}", template, p.vars, env)
        return problems

    def job_problems(self, job: Job, p: Params, ours: TeamSpec, theirs: TeamSpec) -> list[str]:
        """What this job needs that is not here, all at once, before anything is started."""
        env = {**os.environ, **p.env}
        problems = self.missing(job.params)
        unknown = sorted(set(job.success) - set(OUTCOMES))
        if unknown:
            problems.append(f"success names {unknown} are not outcomes; known: {list(OUTCOMES)}")
        for kind, team in (("formation", ours), ("opponent", theirs)):
            where = f"{kind} {team.label}"
            for key in ("player", "coach"):
                template = getattr(team, key)
                if template:
                    problems += _template_problems(
                        f"{where}.{key}", template, {**p.vars, **team.vars}, env
                    )
            problems += _formation_problems(where, team, p.move_players_home)
        return problems

    def check_job(self, job: Job) -> list[str]:
        """Everything this job would lack here (the worker's start-up check)."""
        try:
            p = cfg.resolve_params(job.params)
            ours = cfg.resolve_team("formation", job.formation_spec, p, job.situation)
            theirs = cfg.resolve_team("opponent", job.opponent_spec, p, job.situation)
        except ConfigError as exc:
            return exc.problems
        return self.job_problems(job, p, ours, theirs)

    def play(self, job: Job, workdir: Path) -> GameOutcome:
        p = cfg.resolve_params(job.params)
        ours = cfg.resolve_team("formation", job.formation_spec, p, job.situation)
        theirs = cfg.resolve_team("opponent", job.opponent_spec, p, job.situation)
        if theirs.team == ours.team:
            theirs = replace(theirs, team=f"{theirs.team[:12]}_op")
        problems = self.job_problems(job, p, ours, theirs)
        if problems:
            raise BackendError(f"job {job.job_id} cannot run here: " + "; ".join(problems))
        workdir.mkdir(parents=True, exist_ok=True)
        with _sigterm_as_exit():
            return Game(self, job, p, ours, theirs, workdir).run()

    def pins(self, job: Job) -> dict[str, str]:
        """What a game of `job` played here would be played with (`common/campaign/pins.py`):
        the values its result reports, computed the same way (`worker/rcss/pins.py`)."""
        p = cfg.resolve_params(job.params)
        teams = {
            job.formation: cfg.resolve_team("formation", job.formation_spec, p),
            job.opponent: cfg.resolve_team("opponent", job.opponent_spec, p),
        }
        server = self.server_version(p.rcssserver, {**os.environ, **p.env})
        return game_pins(server, p, teams, {**os.environ, **p.env}, self.file_hash)

    def file_hash(self, path: Path) -> str:
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        if key not in self._hashes:
            digest = hashlib.sha256()
            with open(path, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    digest.update(chunk)
            self._hashes[key] = digest.hexdigest()
        return self._hashes[key]


def _template_problems(where: str, template: str, vars_: dict[str, str], env: dict) -> list[str]:
    values = {**{k: "0" for k in PLACEHOLDERS}, **vars_}
    try:
        argv = expand(template, values)
    except ConfigError as exc:
        return [f"{where}: {p}" for p in exc.problems]
    problem = program_problem(argv, env)
    return [] if problem is None else [f"{where}: {problem}"]


def _formation_problems(where: str, team: TeamSpec, need_home: bool) -> list[str]:
    for key in ("formation_dir", "formation_file", "base_formation_dir"):
        value = getattr(team, key)
        if value is not None and (problem := unset_variable(f"{where}.{key}: {value}", value)):
            return [problem]
    if team.formation_dir is not None:
        root = team.formation_dir
        if not root.is_dir():
            return [f"{where}: formation_dir {root} is not a directory"]
        absent = [n for n in cfg.HELIOS_FORMATION_FILES if not (root / n).is_file()]
        if absent:
            return [f"{where}: formation_dir {root} lacks {', '.join(absent)}"]
    else:
        assert team.formation_file is not None
        if not team.formation_file.is_file():
            return [f"{where}: formation_file {team.formation_file} does not exist"]
        if team.base_formation_dir is None or not team.base_formation_dir.is_dir():
            return [
                f"{where}: formation_file needs base_formation_dir (the team's other "
                f"formation files), got {team.base_formation_dir}"
            ]
    if need_home:
        home = _home_file(team)
        try:
            read_formation(home)
        except InvalidInputError as exc:
            return [f"{where}: move_players_home needs a readable {team.home_formation}: {exc}"]
    return []


def _home_file(team: TeamSpec) -> Path:
    """The file whose home positions the team is moved to before a corner."""
    if team.formation_dir is not None:
        return team.formation_dir / team.home_formation
    assert team.formation_file is not None and team.base_formation_dir is not None
    if team.formation_role == team.home_formation:
        return team.formation_file
    return team.base_formation_dir / team.home_formation


@contextlib.contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """Turn SIGTERM into SystemExit while a game runs, so that its clean-up always happens."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    if previous is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        yield
    finally:
        if previous is signal.SIG_DFL:
            signal.signal(signal.SIGTERM, previous)


def _exit_on_signal(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)
