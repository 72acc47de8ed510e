"""Backend `rcss`: one real corner-kick-only game per job, rcssserver plus two teams.

`play()` leases a port triple, starts the server and the teams (ours first so that it
plays on the left, goalie first, coaches last), stages the job's corner kicks through
the trainer, and counts what became of them. Every process of the game is in one process
group that is killed on every way out, including a time-out and SIGTERM. A game that
lost a player, left a corner unresolved or whose server did not exit cleanly raises
GameFailedError: it does not count, and the coordinator retries it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import resource
import shutil
import signal
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from cornerfarm.common.errors import BackendError, ConfigError, GameFailedError, InvalidInputError
from cornerfarm.common.messages import Job
from cornerfarm.worker.backends.base import GameOutcome
from cornerfarm.worker.rcss import settings as cfg
from cornerfarm.worker.rcss.formations import Formation, read_formation
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from cornerfarm.worker.rcss.ports import lease_ports
from cornerfarm.worker.rcss.server import ServerSettings, server_command, server_env, server_version
from cornerfarm.worker.rcss.settings import Params, TeamSpec, check_spec  # noqa: F401 (API)
from cornerfarm.worker.rcss.teams import PLACEHOLDERS, ProcessGroup, expand, program_problem
from cornerfarm.worker.rcss.trainer import (
    CornerPlan,
    GameRecord,
    Point,
    Trainer,
    end_game,
    play_corners,
    rules_from_server,
    wait_for_players,
)

SETTLE_STEPS = 20
"""Cycles given to the coaches after they start, before the first corner."""
SERVER_EXIT_S = 10.0
"""Seconds the server has to exit after `time_over` (it waits 20 cycles)."""
INIT_TIMEOUT_S = 10.0


class RcssBackend:
    """Corner-kick-only games on a real rcssserver (see settings.py for the keys)."""

    name = "rcss"

    def __init__(self) -> None:
        self._versions: dict[str, str] = {}
        self._hashes: dict[tuple[str, int, int], str] = {}

    def version(self) -> str:
        """The version of the server this backend last ran (or would run by default)."""
        if self._versions:
            return list(self._versions.values())[-1]
        binary = os.environ.get(cfg.ENV_SERVER) or cfg.DEFAULT_SERVER
        try:
            return self._server_version(binary, None)
        except BackendError:
            return "rcssserver (not found)"

    def _server_version(self, binary: str, env: dict[str, str] | None) -> str:
        if binary not in self._versions:
            self._versions[binary] = f"rcssserver {server_version(binary, env)}"
        return self._versions[binary]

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
                self._server_version(p.rcssserver, env)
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
            ours = cfg.resolve_team("formation", job.formation_spec, p)
            theirs = cfg.resolve_team("opponent", job.opponent_spec, p)
        except ConfigError as exc:
            return exc.problems
        return self.job_problems(job, p, ours, theirs)

    def play(self, job: Job, workdir: Path) -> GameOutcome:
        p = cfg.resolve_params(job.params)
        ours = cfg.resolve_team("formation", job.formation_spec, p)
        theirs = cfg.resolve_team("opponent", job.opponent_spec, p)
        if theirs.team == ours.team:
            theirs = replace(theirs, team=f"{theirs.team[:12]}_op")
        problems = self.job_problems(job, p, ours, theirs)
        if problems:
            raise BackendError(f"job {job.job_id} cannot run here: " + "; ".join(problems))
        workdir.mkdir(parents=True, exist_ok=True)
        with _sigterm_as_exit():
            return _Game(self, job, p, ours, theirs, workdir).run()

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
        if value is not None and "$" in str(value):
            return [f"{where}.{key}: {value}: an environment variable in it is not set"]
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


class _Game:
    def __init__(
        self,
        backend: RcssBackend,
        job: Job,
        p: Params,
        ours: TeamSpec,
        theirs: TeamSpec,
        workdir: Path,
    ) -> None:
        self.backend, self.job, self.p = backend, job, p
        self.ours, self.theirs = ours, theirs
        self.workdir = workdir
        self.group = ProcessGroup()
        self.deadline = 0.0
        self.server_label = "rcssserver"

    def run(self) -> GameOutcome:
        started = time.monotonic()
        cpu0 = _children_cpu()
        self.deadline = started + self.p.time_limit(self.job.corner_kicks)
        dirs = {
            side: self._lay_out(team, side) for side, team in (("l", self.ours), ("r", self.theirs))
        }
        transcript = (
            open(self.workdir / "trainer.log", "w", encoding="utf-8")  # noqa: SIM115
            if self.p.transcript
            else None
        )
        lease = lease_ports(self.p.port_base)
        trainer: Trainer | None = None
        try:
            ports = lease.triple
            env = server_env(self.workdir / "home", {**os.environ, **self.p.env})
            settings = ServerSettings(
                binary=self.p.rcssserver,
                ports=ports,
                log_dir=self.workdir,
                seed=self.job.seed,
                half_time_s=self.p.half_time_s,
                game_log=self.p.game_log,
                text_log=self.p.text_log,
                options=self.p.server_options,
            )
            server = self.group.start(
                self.server_label,
                server_command(settings),
                env=env,
                cwd=self.workdir,
                log=self.workdir / "rcssserver.log",
            )
            trainer = Trainer(
                self.p.host,
                ports.coach_port,
                transcript=transcript,
                think_timeout_s=self.p.think_timeout_s,
            )
            trainer.connect(INIT_TIMEOUT_S)
            side = self._start_teams(trainer, dirs, env, ports)
            record = self._play(trainer, side, dirs)
            end_game(trainer, lambda: server.poll() is not None, SERVER_EXIT_S)
            try:
                rc = server.wait(timeout=SERVER_EXIT_S)
            except Exception as exc:
                raise GameFailedError(
                    f"rcssserver did not exit within {SERVER_EXIT_S:.0f} s of time_over"
                ) from exc
            if rc != 0:
                raise GameFailedError(f"rcssserver exited with code {rc}{self._tail('rcssserver')}")
        finally:
            self.group.kill()
            if trainer is not None:
                trainer.close()
            if transcript is not None:
                transcript.close()
            lease.release()
        return self._outcome(record, side, ports.port, started, cpu0, dirs)

    # -- teams ----------------------------------------------------------------------

    def _lay_out(self, team: TeamSpec, side: str) -> Path:
        """The team's formation directory: its own, or a copy of the base with its file in."""
        if team.formation_dir is not None:
            return team.formation_dir
        assert team.formation_file is not None and team.base_formation_dir is not None
        target = self.workdir / f"formations_{side}"
        target.mkdir(parents=True, exist_ok=True)
        for name in cfg.HELIOS_FORMATION_FILES:
            source = team.base_formation_dir / name
            if source.is_file():
                shutil.copyfile(source, target / name)
        shutil.copyfile(team.formation_file, target / team.formation_role)
        return target

    def _start_teams(self, trainer: Trainer, dirs: dict[str, Path], env: dict, ports) -> str:
        order = (("l", self.ours), ("r", self.theirs))
        for side, team in order:
            steps = (
                ((1,), 1, f"{team.label}'s goalie"),
                (range(2, 12), 11, f"11 players of {team.label}"),
            )
            for unums, players, what in steps:
                self._launch(team, side, dirs[side], env, ports, unums=unums)
                wait_for_players(
                    trainer,
                    lambda c, t=team, n=players: c.get(t.team, 0) >= n,
                    timeout_s=self._left(self.p.connect_timeout_s),
                    health=self._health_connecting,
                    what=what,
                )
        for side, team in order:
            if team.coach:
                self._launch(team, side, dirs[side], env, ports, unums=(), coach=True)
        for _ in range(SETTLE_STEPS):
            trainer.next_cycle()
            self._health_connecting()
            trainer.done()
        trainer.send("(team_names)")
        trainer.done()
        trainer.next_cycle()
        names = trainer.observer.team_names
        if names.get("l") == self.ours.team and names.get("r") == self.theirs.team:
            return "l"
        if names.get("r") == self.ours.team and names.get("l") == self.theirs.team:
            return "r"
        raise GameFailedError(
            f"the server reports teams {names}, expected {self.ours.team} and {self.theirs.team}"
        )

    def _launch(
        self,
        team: TeamSpec,
        side: str,
        formation_dir: Path,
        env: dict,
        ports,
        unums,
        coach: bool = False,
    ) -> None:
        values: dict[str, object] = {
            **self.p.vars,
            **team.vars,
            "host": self.p.host,
            "port": ports.port,
            "coach_port": ports.coach_port,
            "olcoach_port": ports.olcoach_port,
            "team": team.team,
            "formation_dir": str(formation_dir),
            "workdir": str(self.workdir),
        }
        log = self.workdir / f"team_{side}.log"
        if coach:
            argv = expand(team.coach, {**values, "goalie_flag": "", "unum": 0})
            self.group.start(f"{team.label} coach", argv, env=env, cwd=self.workdir, log=log)
            return
        for unum in unums:
            flag = team.goalie_flag if unum == 1 else ""
            argv = expand(team.player, {**values, "goalie_flag": flag, "unum": unum})
            self.group.start(
                f"{team.label} player {unum}", argv, env=env, cwd=self.workdir, log=log
            )

    def _left(self, limit: float) -> float:
        return max(0.0, min(limit, self.deadline - time.monotonic()))

    def _health_connecting(self) -> None:
        self._check_time()
        self._check_processes()

    def _check_time(self) -> None:
        if time.monotonic() > self.deadline:
            raise GameFailedError(
                f"game exceeded its time limit of {self.p.time_limit(self.job.corner_kicks):.0f} s"
            )

    def _check_processes(self) -> None:
        exited = self.group.exited()
        if exited:
            label, rc = exited[0]
            log = "rcssserver" if label == self.server_label else None
            raise GameFailedError(
                f"{label} exited with code {rc} during the game{self._tail(log) if log else ''}"
            )

    def _tail(self, name: str) -> str:
        path = self.workdir / f"{name}.log"
        try:
            lines = path.read_text(errors="replace").strip().splitlines()[-3:]
        except OSError:
            return ""
        return (": " + " | ".join(lines)) if lines else ""

    # -- corners --------------------------------------------------------------------

    def _play(self, trainer: Trainer, side: str, dirs: dict[str, Path]) -> GameRecord:
        rules = rules_from_server(
            self.p.judge(self.ours.team, side), trainer.observer.server_params
        )
        homes = self._homes(side, dirs) if self.p.move_players_home else None
        plan = CornerPlan(
            corners=self.job.corner_kicks,
            rules=rules,
            corner_sides=self.p.corner_signs(),
            homes=homes,
            max_restages=self.p.max_restages,
        )
        teams = (self.ours.team, self.theirs.team)

        def health(cycle) -> None:
            self._check_time()
            self._check_processes()
            counts = trainer.observer.team_counts()
            if any(counts.get(t, 0) != 11 for t in teams):
                raise GameFailedError(
                    f"a player left the game at trainer step {cycle.step}: on the field {counts}"
                )

        return play_corners(trainer, plan, health=health)

    def _homes(self, side: str, dirs: dict[str, Path]):
        """Ball -> home positions of both teams, each from its own formation file."""
        ours_sign = 1.0 if side == "l" else -1.0
        formations: list[tuple[str, Formation, float]] = [
            (self.ours.team, read_formation(dirs["l"] / self.ours.home_formation), ours_sign),
            (self.theirs.team, read_formation(dirs["r"] / self.theirs.home_formation), -ours_sign),
        ]

        def homes(ball: Point) -> dict[str, tuple[Point, ...]]:
            result = {}
            for team, formation, sign in formations:
                own = formation.home((sign * ball[0], sign * ball[1]))
                result[team] = tuple((sign * x, sign * y) for x, y in own)
            return result

        return homes

    # -- result ---------------------------------------------------------------------

    def _outcome(
        self,
        record: GameRecord,
        side: str,
        port: int,
        started: float,
        cpu0: float,
        dirs: dict[str, Path],
    ) -> GameOutcome:
        counts = {name: 0 for name in OUTCOMES}
        for verdict in record.verdicts:
            counts[verdict.outcome] += 1
        n = len(record.verdicts)
        k = sum(counts[name] for name in set(self.job.success))
        provenance = {
            "rcssserver": self.backend._server_version(self.p.rcssserver, None),
            "host": socket.gethostname(),
            "port": port,
            "seed": self.job.seed,
            "side": side,
            "cycles": record.steps,
            "wall_s": round(time.monotonic() - started, 3),
            "cpu_s": round(_children_cpu() - cpu0, 3),
            "restaged": len(record.restaged),
            "restage_reasons": sorted({v.reason for v in record.restaged}),
            "corners": [
                [v.outcome, (v.kick_step or v.end_step) - v.staged_step, v.end_step - v.staged_step]
                for v in record.verdicts
            ],
            "move_players_home": self.p.move_players_home,
            "launch_sha256": self._launch_hashes(),
            "formation_sha256": {
                self.ours.label: self._dir_hash(dirs["l"]),
                self.theirs.label: self._dir_hash(dirs["r"]),
            },
        }
        return GameOutcome(n=n, k=k, outcomes=counts, provenance=provenance)

    def _launch_hashes(self) -> dict[str, str]:
        hashes = {}
        for team in (self.ours, self.theirs):
            values = {**{k: "{" + k + "}" for k in PLACEHOLDERS}, **self.p.vars, **team.vars}
            digest = hashlib.sha256()
            for template in (team.player, team.coach):
                if not template:
                    continue
                argv = expand(template, values)
                digest.update("\0".join(argv).encode())
                program = shutil.which(argv[0]) or argv[0]
                if Path(program).is_file():
                    digest.update(self.backend.file_hash(Path(program)).encode())
            hashes[team.label] = digest.hexdigest()
        return hashes

    def _dir_hash(self, root: Path) -> str:
        digest = hashlib.sha256()
        for name in cfg.HELIOS_FORMATION_FILES:
            path = root / name
            if path.is_file():
                digest.update(name.encode() + b"\0" + self.backend.file_hash(path).encode())
        return digest.hexdigest()


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime
