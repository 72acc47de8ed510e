"""A farm's processes on this machine: a free loopback port and a worker's command line.

The demo, the tests and the benchmarks start their workers through these, so a worker
they start is started the way a user starts one.
"""

from __future__ import annotations

import socket
import sys
from pathlib import Path


def free_port() -> int:
    """A TCP port on 127.0.0.1 nothing listens on now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cornerfarm_command(*args: str) -> list[str]:
    """`cornerfarm ARGS` run by this interpreter (no console script needed on PATH)."""
    return [sys.executable, "-m", "cornerfarm.cli.main", *args]


def worker_args(endpoint: str, worker_id: str, scratch: Path, *extra: str) -> list[str]:
    """`cornerfarm worker`'s arguments for a worker named `worker_id` connecting to
    `endpoint`, its spool and game directories in `scratch`, then `extra`."""
    return [
        "worker",
        "--connect",
        endpoint,
        "--id",
        worker_id,
        "--spool",
        str(scratch / f"spool-{worker_id}.db"),
        "--workdir",
        str(scratch / f"games-{worker_id}"),
        *extra,
    ]
