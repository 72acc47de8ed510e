"""One real corner-kick-only game: ports, server, teams, the trainer's corners, the result.

Every process of the game is in one process group that is killed on every way out,
including a time-out and SIGTERM. A game that lost a player, left a corner unresolved or
whose server did not exit cleanly raises GameFailedError: it does not count, and the
coordinator retries it.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import time
from pathlib import Path
from typing import Protocol

from cornerfarm.common.errors import GameFailedError
from cornerfarm.common.messages import Job
from cornerfarm.worker.backends.base import GameOutcome
from cornerfarm.worker.rcss import settings as cfg
from cornerfarm.worker.rcss.cpu import children_cpu, cpu_split
from cornerfarm.worker.rcss.formations import Formation, read_formation
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from cornerfarm.worker.rcss.pins import game_pins
from cornerfarm.worker.rcss.ports import lease_ports
from cornerfarm.worker.rcss.server import ServerSettings, server_command, server_env
from cornerfarm.worker.rcss.settings import Params, TeamSpec
from cornerfarm.worker.rcss.startup import team_names, wait_for_players
from cornerfarm.worker.rcss.teams import ProcessGroup, expand
from cornerfarm.worker.rcss.trainer import (
    CornerPlan,
    GameRecord,
    Point,
    Trainer,
    end_game,
    play_corners,
    rules_from_server,
)

SETTLE_STEPS = 20
"""Cycles given to the coaches after they start, before the first corner."""
SERVER_EXIT_S = 10.0
"""Seconds the server has to exit after `time_over` (it waits 20 cycles)."""
INIT_TIMEOUT_S = 10.0
STOP_CHECK_S = 0.5
"""How often a game checks that none of its programs is stopped (SIGSTOP, a debugger)."""


class GameHost(Protocol):
    """What a game asks of its backend: cached file hashes and the server's version."""

    def file_hash(self, path: Path) -> str: ...

    def server_version(self, binary: str, env: dict[str, str] | None) -> str: ...


class Game:
    """One job's game, from the port lease to the last process of its group."""

    def __init__(
        self,
        backend: GameHost,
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
        self.next_stop_check = 0.0
        self.server_label = "rcssserver"

    def run(self) -> GameOutcome:
        started = time.monotonic()
        cpu0, trainer0 = children_cpu(), time.thread_time()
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
                log_dir=Path("."),  # the server runs in the workdir: rcssserver's own
                # parser splits its arguments at spaces, so no path of ours goes there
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
            trainer.deadline = self.deadline
            trainer.past_deadline = self._over_time()
            try:
                trainer.connect(INIT_TIMEOUT_S)
                side = self._start_teams(trainer, dirs, env, ports)
            except GameFailedError:
                self._check_processes()  # a program that died or stopped says it better
                raise
            record = self._play(trainer, side, dirs)
            split = cpu_split(self.group.cpu_s(), self.server_label, time.thread_time() - trainer0)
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
        return self._outcome(record, side, ports.port, started, cpu0, split)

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
        names = team_names(trainer, health=self._health_connecting)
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
            raise GameFailedError(self._over_time())

    def _over_time(self) -> str:
        return f"game exceeded its time limit of {self.p.time_limit(self.job.corner_kicks):.0f} s"

    def _check_processes(self) -> None:
        exited = self.group.exited()
        if exited:
            label, rc = exited[0]
            log = "rcssserver" if label == self.server_label else None
            how = (
                f"was killed by {signal.Signals(-rc).name}" if rc < 0 else f"exited with code {rc}"
            )
            raise GameFailedError(f"{label} {how} during the game{self._tail(log) if log else ''}")
        now = time.monotonic()
        if now >= self.next_stop_check:  # /proc reads: twice a second is enough
            self.next_stop_check = now + STOP_CHECK_S
            stopped = self.group.stopped()
            if stopped:
                raise GameFailedError(
                    f"{stopped[0]} is stopped (not exited): it no longer plays, so the game "
                    "does not count"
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
        judge = self.p.judge(self.ours.team, side, self.job.situation, self.job.success)
        rules = rules_from_server(judge, trainer.observer.server_params)
        homes = self._homes(side, dirs) if self.p.move_players_home else None
        plan = CornerPlan(
            corners=self.job.corner_kicks,
            rules=rules,
            corner_sides=self.p.corner_signs(),
            homes=homes,
            max_restages=self.p.max_restages,
            taker=self.ours.team if self.p.taker_at_ball and homes is not None else None,
            spots=tuple((float(x), float(y)) for x, y in self.job.spots),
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

        try:
            return play_corners(trainer, plan, health=health)
        except GameFailedError:
            self._check_processes()  # a program that died or stopped says it better
            raise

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
        cpu_split: dict[str, float],
    ) -> GameOutcome:
        counts = {name: 0 for name in OUTCOMES}
        for verdict in record.verdicts:
            counts[verdict.outcome] += 1
        n = len(record.verdicts)
        k = sum(counts[name] for name in set(self.job.success))
        server = self.backend.server_version(self.p.rcssserver, None)
        provenance = {
            "rcssserver": server,
            "host": socket.gethostname(),
            "port": port,
            "seed": self.job.seed,
            "side": side,
            "cycles": record.steps,
            "wall_s": round(time.monotonic() - started, 3),
            "cpu_s": round(children_cpu() - cpu0, 3),
            "trainer_cpu_s": cpu_split["trainer"],
            "cpu_split_s": cpu_split,
            "restaged": len(record.restaged),
            "server_errors": record.errors,
            "server_error_kinds": list(record.error_kinds),
            "unseen_cycles": record.unseen,
            "restage_reasons": sorted({v.reason for v in record.restaged}),
            "corners": [
                [v.outcome, (v.kick_step or v.end_step) - v.staged_step, v.end_step - v.staged_step]
                for v in record.verdicts
            ],
            "situation": str(self.job.situation),
            "move_players_home": self.p.move_players_home,
            "taker_at_ball": self.p.taker_at_ball,
            "pins": game_pins(
                server,
                self.p,
                {self.ours.label: self.ours, self.theirs.label: self.theirs},
                {**os.environ, **self.p.env},
                self.backend.file_hash,
            ),
        }
        return GameOutcome(n=n, k=k, outcomes=counts, provenance=provenance)
