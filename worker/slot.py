"""One game slot: a process of its own that plays the jobs its worker hands it.

Games are CPU-heavy and may hang or crash, so they never run in the bus process. The
worker writes one JSON line per job to this process's stdin and reads one JSON line
back. Run as `python -m cornerfarm.worker.slot`.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import sys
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


def main() -> int:
    # The worker drains by itself; a SIGTERM to this process means "stop now", and the
    # SystemExit lets each backend's finally-blocks clean up its game processes.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    backends: dict[str, GameBackend] = {}
    out = sys.stdout
    sys.stdout = sys.stderr  # a backend's stray prints must not corrupt the answer stream
    for line in sys.stdin:
        if not line.strip():
            continue
        answer = play_one(line, backends)
        out.write(json.dumps(answer) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
