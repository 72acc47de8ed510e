"""Team launch templates, and the one process group that holds every process of a game.

A template is a command line with placeholders, expanded token by token after shell-like
splitting, so a value with spaces stays one argument and a placeholder that expands to
nothing (`{goalie_flag}` for a field player) drops out. Every process of a game (server,
22 players, 2 coaches) joins the server's process group; clean-up signals that group, and
never looks a process up by name.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO

from cornerfarm.common.campaign.rcss_spec import PLACEHOLDERS, expand  # noqa: F401 (API)
from cornerfarm.common.errors import BackendError

KILL_GRACE_S = 2.0
"""Seconds between SIGTERM and SIGKILL to the game's process group."""
GROUP_GONE_S = 2.0
"""After SIGKILL, how long to wait for the group's last processes (grandchildren) to die."""
CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
"""Units of the CPU times in /proc/PID/stat."""


def unset_variable(where: str, value: object) -> str | None:
    """Why `value` cannot be used: a `$VARIABLE` in it was left unexpanded (not set)."""
    if "$" not in str(value):
        return None
    names = sorted(set(re.findall(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)", str(value))))
    if not names:
        return f"{where}: it holds a '$' that names no environment variable"
    return f"{where}: environment variable {', '.join(names)} is not set (export it)"


def program_problem(argv: list[str], env: Mapping[str, str] | None = None) -> str | None:
    """Why the program of `argv` cannot be started here, or None when it can."""
    program = argv[0]
    if (problem := unset_variable(repr(program), program)) is not None:
        return problem
    search = (env or os.environ).get("PATH", os.defpath)
    if os.sep in program:
        path = Path(program)
        if not path.is_file():
            return f"{program} does not exist"
        if not os.access(path, os.X_OK):
            return f"{program} is not executable"
        return None
    if shutil.which(program, path=search) is None:
        return f"{program!r} is not on PATH"
    return None


class ProcessGroup:
    """The processes of one game, in one process group led by the first one started."""

    def __init__(self) -> None:
        self.pgid: int | None = None
        self.processes: list[tuple[str, subprocess.Popen[bytes]]] = []
        self._logs: list[IO[bytes]] = []

    def start(
        self,
        label: str,
        argv: list[str],
        *,
        env: Mapping[str, str],
        cwd: Path,
        log: Path,
    ) -> subprocess.Popen[bytes]:
        out = open(log, "ab")  # noqa: SIM115 - closed in close()
        self._logs.append(out)
        try:
            proc = subprocess.Popen(
                argv,
                env=dict(env),
                cwd=cwd,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                process_group=0 if self.pgid is None else self.pgid,
            )
        except OSError as exc:
            raise BackendError(f"cannot start {label} ({argv[0]}): {exc.strerror}") from exc
        if self.pgid is None:
            self.pgid = proc.pid
        self.processes.append((label, proc))
        return proc

    def exited(self) -> list[tuple[str, int]]:
        """(label, exit code) of every process that has ended."""
        return [(label, rc) for label, p in self.processes if (rc := p.poll()) is not None]

    def stopped(self) -> list[str]:
        """Labels of the processes that are stopped (state T or t in /proc): alive, but
        they will never act again by themselves."""
        return [label for label, p in self.processes if _state(p.pid) in ("T", "t")]

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds (user + system) each live process has used so far, by label, from
        /proc (Linux; empty elsewhere). Read before the game ends: a reaped process's time
        only shows in this process's RUSAGE_CHILDREN, summed with all the others."""
        used = {}
        for label, proc in self.processes:
            try:
                fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            used[label] = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
        return used

    def kill(self, grace_s: float = KILL_GRACE_S) -> None:
        """SIGTERM the whole group, SIGKILL it after `grace_s`, reap everything."""
        if self.pgid is not None:
            self._signal(signal.SIGTERM)
            self._signal(signal.SIGCONT)  # a stopped process acts on SIGTERM only once resumed
            deadline = time.monotonic() + grace_s
            for _, proc in self.processes:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    break
            self._signal(signal.SIGKILL)
        for _, proc in self.processes:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        if self.pgid is not None:
            self._wait_group_gone(GROUP_GONE_S)
        for out in self._logs:
            out.close()
        self._logs.clear()

    def _wait_group_gone(self, timeout_s: float) -> None:
        """SIGKILL is delivered asynchronously: wait (bounded) until no process of the group
        is left running, grandchildren included (a zombie awaiting its reaper may remain)."""
        assert self.pgid is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                os.killpg(self.pgid, 0)
            except (ProcessLookupError, PermissionError):
                return
            if all(_is_zombie(pid) for pid in _group_members(self.pgid)):
                return
            time.sleep(0.01)

    def _signal(self, sig: signal.Signals) -> None:
        assert self.pgid is not None
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pgid, sig)


def _state(pid: int) -> str:
    """A process's state letter from /proc ('' when it is gone or there is no /proc)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def _group_members(pgid: int) -> list[int]:
    """Pids whose process group is `pgid` (Linux /proc; empty elsewhere)."""
    members = []
    for entry in Path("/proc").iterdir() if Path("/proc").is_dir() else []:
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid:
                members.append(int(entry.name))
    return members


def _is_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True
