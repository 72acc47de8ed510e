"""rcssserver's command line for a corner-kick-only game, and a config home of its own.

The server runs in synch mode (as fast as the agents allow) with the trainer as offline
coach and the automatic referee on (`coach_w_referee`: with plain `coach` no goal or ball
out is ever called), in auto mode so that it exits by itself after `time_over`. Half time
is long rather than -1: with -1 helios-base believes the game is in its last minutes and
delays every set play when it leads.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from cornerfarm.common.errors import BackendError
from cornerfarm.worker.rcss.ports import PortTriple

HALF_TIME_S = 3000
"""Half time in seconds of game time (30000 cycles): far beyond any set of staged corners."""
GAME_OVER_WAIT = 20
"""Cycles the server waits after `time_over` before it exits (default 100)."""
CONNECT_WAIT = 3000
"""Cycles the server waits for 22 players before kicking off by itself (default 300)."""
GAME_LOG_COMPRESSION = 6
"""gzip level of the optional game log."""


@dataclass(frozen=True)
class ServerSettings:
    binary: str
    ports: PortTriple
    log_dir: Path
    seed: int
    half_time_s: int = HALF_TIME_S
    game_log: bool = False
    text_log: bool = False
    options: dict[str, str] = field(default_factory=dict)
    """Further `server::NAME` / `player::NAME` settings from the campaign; they win."""


def server_command(s: ServerSettings) -> list[str]:
    """The argument vector that starts rcssserver for one game."""
    settings = {
        "server::port": s.ports.port,
        "server::coach_port": s.ports.coach_port,
        "server::olcoach_port": s.ports.olcoach_port,
        "server::synch_mode": "true",
        "server::coach_w_referee": "true",
        "server::coach": "false",
        "server::auto_mode": "true",
        "server::half_time": s.half_time_s,
        "server::nr_extra_halfs": 0,
        "server::penalty_shoot_outs": "false",
        "server::connect_wait": CONNECT_WAIT,
        "server::game_over_wait": GAME_OVER_WAIT,
        "server::game_logging": _bool(s.game_log),
        "server::text_logging": _bool(s.text_log),
        "server::game_log_dir": str(s.log_dir),
        "server::text_log_dir": str(s.log_dir),
        "server::game_log_dated": "false",
        "server::text_log_dated": "false",
        "server::game_log_fixed": "true",
        "server::game_log_fixed_name": "game",
        "server::text_log_fixed": "true",
        "server::text_log_fixed_name": "game",
        "server::game_log_compression": GAME_LOG_COMPRESSION,
        "server::text_log_compression": GAME_LOG_COMPRESSION,
        "server::keepaway_logging": "false",
        "server::profile": "false",
        "player::random_seed": s.seed,
    }
    settings.update(s.options)
    return [s.binary, *(f"{name}={value}" for name, value in settings.items())]


def _bool(value: bool) -> str:
    return "true" if value else "false"


def server_env(home: Path, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment that gives rcssserver its own config directory and HOME."""
    home.mkdir(parents=True, exist_ok=True)
    (home / ".rcssserver").mkdir(exist_ok=True)
    env = dict(os.environ if base is None else base)
    env["HOME"] = str(home)
    env["RCSS_CONF_DIR"] = str(home / ".rcssserver")
    return env


def server_version(binary: str, env: dict[str, str] | None = None, timeout: float = 10.0) -> str:
    """rcssserver's version as it prints it (`rcssserver-19.0.0` -> `19.0.0`)."""
    try:
        # rcssserver writes its config files even for --version: keep them in a scratch home.
        with tempfile.TemporaryDirectory(prefix="rcss-version-") as scratch:
            done = subprocess.run(
                [binary, "--version"],
                capture_output=True,
                text=True,
                timeout=timeout,
                env=server_env(Path(scratch), env),
                cwd=scratch,
                stdin=subprocess.DEVNULL,
            )
    except FileNotFoundError as exc:
        raise BackendError(f"rcssserver not found at {binary!r}") from exc
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BackendError(f"rcssserver at {binary!r} does not run: {exc}") from exc
    for line in (done.stdout + "\n" + done.stderr).splitlines():
        line = line.strip()
        if line.startswith("rcssserver-"):
            return line.removeprefix("rcssserver-")
    first = (done.stderr or done.stdout).strip().splitlines()[:1]
    raise BackendError(
        f"rcssserver at {binary!r} printed no version (exit {done.returncode}): "
        f"{first[0] if first else 'no output'}"
    )
