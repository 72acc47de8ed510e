"""The progress topics as the dashboards keep them: each sample checked, filed, and the
workers the coordinator no longer speaks of forgotten.

Anyone on the bus can publish under the progress keys, so a sample is filed only when
it is a JSON object with finite numbers that keeps its declaration (`common/progress.py`,
what the coordinator publishes): a stranger's sample cannot break a page, inject markup
through a number, or make `monitor --once --json` print what is not JSON.
"""

from __future__ import annotations

import json
import logging
import math
from typing import Any

from cornerfarm.common import progress
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.keys import Keys

log = logging.getLogger(__name__)

MAX_WORKERS = progress.MAX_WORKERS
"""Workers kept at most: a flood of made-up names cannot fill a dashboard's memory."""
QUIET_S = 15.0
"""A worker the coordinator has not published for this long is forgotten (it publishes
each one every second while it knows it)."""


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # 1e999: JSON text, but no number JSON can write back
        raise ValueError(f"{text[:40]} is out of range")
    return value


def progress_body(key: str, payload: bytes) -> dict[str, Any] | None:
    """A progress sample's JSON object with finite numbers only, or None (logged)."""
    try:
        body = json.loads(payload, parse_constant=_refuse_constant, parse_float=_finite)
    except (ValueError, RecursionError) as exc:
        log.info("monitor: ignored a progress sample on %s: %s", key, exc)
        return None
    if not isinstance(body, dict):
        log.info("monitor: ignored a progress sample on %s: not a JSON object", key)
        return None
    return body


def empty_state() -> dict[str, Any]:
    return {"summary": None, "clusters": {}, "workers": {}}


def file_progress(
    state: dict[str, Any],
    key: str,
    body: dict[str, Any],
    keys: Keys,
    seen: dict[str, float] | None = None,
    now: float = 0.0,
) -> bool:
    """Put one progress sample where the dashboards look for it; False (logged) if it is
    not of the coordinator's shape. `seen` records when each worker was last published."""
    kind, declared = _kind(key, keys)
    if declared is None:
        log.info("monitor: ignored a sample on %s: not a progress topic", key)
        return False
    try:
        body = progress.checked(body, declared)
    except DecodeError as exc:
        log.info("monitor: ignored a progress sample on %s: %s", key, exc)
        return False
    if kind == "summary":
        state["summary"] = body
        return True
    if kind == "cluster":
        state["clusters"][body.get("cluster", key.rsplit("/", 1)[-1])] = body
        return True
    worker = body.get("worker", key.rsplit("/", 1)[-1])
    workers = state["workers"]
    if worker not in workers and len(workers) >= MAX_WORKERS:
        log.info("monitor: ignored worker %s: %d workers shown already", worker, MAX_WORKERS)
        return False
    entry = workers.setdefault(worker, {"worker": worker})
    if kind == "worker state":
        entry.update({"state": body.get("state"), "spooled": body.get("spooled")})
    else:
        entry.update(body)
        if seen is not None:
            seen[worker] = now
    return True


def _kind(key: str, keys: Keys) -> tuple[str, type[Any] | None]:
    if key == keys.progress_summary:
        return "summary", progress.Summary
    if key.startswith(f"{keys.prefix}/progress/cluster/"):
        return "cluster", progress.ClusterProgress
    if key.startswith(f"{keys.prefix}/progress/worker-state/"):
        return "worker state", progress.WorkerStateView
    if key.startswith(f"{keys.prefix}/progress/worker/"):
        return "worker", progress.WorkerProgress
    return "progress topic", None


def forget_quiet(state: dict[str, Any], seen: dict[str, float], now: float) -> list[str]:
    """Forget the workers the coordinator has stopped publishing (it forgets a lost
    worker); those only ever heard of through their own state topic too, once quiet."""
    for name in state["workers"]:
        seen.setdefault(name, now)
    gone = [name for name, at in seen.items() if now - at > QUIET_S]
    for name in gone:
        state["workers"].pop(name, None)
        del seen[name]
    return gone
