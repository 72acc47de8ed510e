"""A worker's start-up check: it takes no job it cannot run."""

from __future__ import annotations

from cornerfarm.common.errors import BackendError
from cornerfarm.worker.backends import load_backend


def preflight(backends: list[str], params: dict | None = None) -> None:
    """Raise BackendError listing everything this machine lacks for these backends."""
    problems: list[str] = []
    for name in backends:
        backend = load_backend(name)
        problems += [f"backend {name}: {item}" for item in backend.missing(params or {})]
    if problems:
        raise BackendError("this machine cannot run games:\n  " + "\n  ".join(problems))
