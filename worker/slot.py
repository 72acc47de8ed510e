"""One game slot: a process of its own that plays the jobs its worker hands it.

Games are CPU-heavy and may hang or crash, so they never run in the bus process. The
worker writes one JSON line per job to this process's stdin and reads one JSON line
back. Run as `python -m cornerfarm.worker.slot`.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from cornerfarm.common import messages
from cornerfarm.common.errors import CornerfarmError, GameFailedError
from cornerfarm.worker.backends import GameBackend, load_backend


def play_one(line: str, backends: dict[str, GameBackend]) -> dict[str, Any]:
    """Play the job on one input line; every failure becomes a failed answer with its reason."""
    started = time.monotonic()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        request = json.loads(line)
        job = messages.job_from_dict(request["job"])
        workdir = Path(request["workdir"])  # a backend that writes files creates it
        backend = backends.get(job.backend)
        if backend is None:
            backend = backends[job.backend] = load_backend(job.backend)
        missing = backend.missing(job.params)
        if missing:
            raise CornerfarmError("this worker lacks " + "; ".join(missing))
        outcome = backend.play(job, workdir)
        if not (0 <= outcome.k <= outcome.n):
            raise GameFailedError(f"backend reported impossible counts n={outcome.n} k={outcome.k}")
        answer: dict[str, Any] = {
            "ok": True,
            "n": outcome.n,
            "k": outcome.k,
            "outcomes": outcome.outcomes,
            "provenance": {**outcome.provenance, "backend_version": backend.version()},
        }
    except CornerfarmError as exc:
        answer = {"ok": False, "reason": str(exc)}
    except Exception as exc:  # the job boundary: a crashed game is a failed result
        answer = {
            "ok": False,
            "reason": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=5),
        }
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    answer["wall_s"] = round(time.monotonic() - started, 3)
    answer["children_cpu_s"] = round(
        (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime), 3
    )
    return answer


PARENT_WATCH_S = 0.1
"""How often a slot checks that its worker is still there."""
PARENT_ENV = "CORNERFARM_SLOT_PARENT"
"""The worker's pid, set when it starts a slot: a worker killed while the slot was still
starting is noticed too."""


def watch_parent(parent: int) -> None:
    """Die with the worker: a slot whose worker is gone (SIGKILLed, say) kills its game's
    process groups at once and stops, instead of finishing a game nobody will collect
    (its job is already being re-issued). A thread, since the main one is in the game."""
    while os.getppid() == parent:
        time.sleep(PARENT_WATCH_S)
    kill_game_groups()
    os.kill(os.getpid(), signal.SIGTERM)


def kill_game_groups() -> None:
    """SIGKILL the process group of every child of this process (a game's server and
    players each lead or join one), but this process's own."""
    own = os.getpgid(0)
    for pid in children_of(os.getpid()):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            group = os.getpgid(pid)
            if group != own:
                os.killpg(group, signal.SIGKILL)


def children_of(parent: int) -> list[int]:
    """Pids whose parent is `parent` (Linux /proc; none elsewhere)."""
    found = []
    for entry in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = entry.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == parent:
            found.append(int(entry.parent.name))
    return found


def main() -> int:
    # The worker drains by itself; a SIGTERM to this process means "stop now", and the
    # SystemExit lets each backend's finally-blocks clean up its game processes.
    signal.signal(signal.SIGTERM, _stop_now)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = int(os.environ.get(PARENT_ENV, os.getppid()))  # the worker, even if gone now
    threading.Thread(target=watch_parent, args=(parent,), daemon=True, name="parent").start()
    backends: dict[str, GameBackend] = {}
    out = sys.stdout
    sys.stdout = sys.stderr  # a backend's stray prints must not corrupt the answer stream
    try:
        for line in sys.stdin:
            if not line.strip():
                continue
            answer = play_one(line, backends)
            out.write(json.dumps(answer) + "\n")
            out.flush()
    finally:  # whatever a backend's cleanup missed (a process started as the signal came)
        kill_game_groups()
    return 0


def _stop_now(signum: int, frame: object) -> None:
    """Exit once: a second SIGTERM must not cut the first one's cleanup short."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(143)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
