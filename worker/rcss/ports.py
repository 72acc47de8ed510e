"""A free rcssserver port triple (players P, trainer P+1, online coaches P+2), locked for one game.

Several games share a host: each takes a triple whose three UDP ports bind now (rcssserver
binds all interfaces, so the check does too) and holds an flock on a lock file named for
the triple while the game runs. The lock outlives nothing: it goes with the process that
holds it, so a killed game never leaves a triple taken.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cornerfarm.common.errors import BackendError

PORT_BASE = 16000
"""First player port tried; far from rcssserver's default 6000 that people use by hand."""
PORT_STEP = 10
"""Distance between triples (helios-base players also probe P+32 for a debug server)."""
PORT_TRIES = 200
LOCK_DIR = Path(tempfile.gettempdir()) / "cornerfarm-rcss-ports"


@dataclass(frozen=True)
class PortTriple:
    port: int
    coach_port: int
    olcoach_port: int


class PortLease:
    """A locked triple; `release()` (or the process ending) frees it."""

    def __init__(self, triple: PortTriple, fd: int, path: Path) -> None:
        self.triple = triple
        self._fd: int | None = fd
        self.path = path

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> PortLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("", port))
        except OSError:
            return False
    return True


def lease_ports(
    base: int = PORT_BASE,
    step: int = PORT_STEP,
    tries: int = PORT_TRIES,
    lock_dir: Path = LOCK_DIR,
) -> PortLease:
    """Lock the first triple from `base` upwards that no other game holds and that binds now."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    for i in range(tries):
        port = base + i * step
        if port + 2 > 65535:
            break
        path = lock_dir / f"{port}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
                continue
            raise
        if all(udp_port_free(p) for p in (port, port + 1, port + 2)):
            try:  # the pid only says who holds it; a full disk must not keep the lock
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            except OSError:
                os.close(fd)
                raise
            return PortLease(PortTriple(port, port + 1, port + 2), fd, path)
        os.close(fd)
    raise BackendError(
        f"no free rcssserver port triple among {tries} from {base} in steps of {step}; "
        f"free some ports or set backend.params.port_base"
    )
