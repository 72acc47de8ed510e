"""Game backends: what actually plays one corner-kick-only game.

Backends are looked up by name and imported only when asked for, so a worker that
plays synthetic games never imports the rcssserver machinery.
"""

from __future__ import annotations

import importlib

from cornerfarm.common.campaign.model import Backend
from cornerfarm.common.errors import BackendError
from cornerfarm.worker.backends.base import GameBackend, GameOutcome

BACKENDS: dict[Backend, str] = {
    Backend.SYNTHETIC: "cornerfarm.worker.backends.synthetic:SyntheticBackend",
    Backend.RCSS: "cornerfarm.worker.rcss.backend:RcssBackend",
}


def load_backend(name: str) -> GameBackend:
    """A fresh backend instance by name; BackendError names the accepted ones."""
    target = BACKENDS.get(name)
    if target is None:
        raise BackendError(f"unknown backend {name!r}; choose one of {', '.join(sorted(BACKENDS))}")
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)()


__all__ = ["BACKENDS", "GameBackend", "GameOutcome", "load_backend"]
