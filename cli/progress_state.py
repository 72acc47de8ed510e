"""The progress topics as the dashboards keep them: each sample checked, filed, and the
workers the coordinator no longer speaks of forgotten.

Anyone on the bus can publish under the progress keys, so a sample is filed only when
it is a JSON object of the shape the coordinator publishes (`coordinator/progress.py`),
with finite numbers: a stranger's sample cannot break a page, inject markup through a
number, or make `monitor --once --json` print what is not JSON.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from typing import Any

from cornerfarm.common.keys import Keys
from cornerfarm.common.messages import MAX_NAME, MAX_SLOTS, MAX_TEXT

log = logging.getLogger(__name__)

QUIET_S = 15.0
"""A worker the coordinator has not published for this long is forgotten (it publishes
each one every second while it knows it)."""
MAX_WORKERS = 4096
"""Workers kept at most: a flood of made-up names cannot fill a dashboard's memory."""
MAX_COUNT = 10**12
"""Above any count, rate or duration in seconds a farm reaches."""
MAX_LISTED = 1024
"""Formations of a cluster, decided pairs: far above any campaign's."""

Check = Callable[[Any], bool]


def _int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any) -> bool:
    return _int(value) or (isinstance(value, float) and math.isfinite(value))


def _count(value: Any) -> bool:
    """A number of games, kicks, slots, seconds...: not negative, and one a farm can reach."""
    return _number(value) and 0 <= value <= MAX_COUNT


def _share(value: Any) -> bool:
    return _number(value) and 0.0 <= value <= 1.0


def _positive(value: Any) -> bool:
    return _number(value) and value > 0


def _optional(check: Check) -> Check:
    return lambda value: value is None or check(value)


def _name(value: Any) -> bool:
    return isinstance(value, str) and len(value) <= MAX_NAME


def _text(value: Any) -> bool:
    return isinstance(value, str) and len(value) <= MAX_TEXT


def _list_of(check: Check, most: int) -> Check:
    return lambda value: (
        isinstance(value, list) and len(value) <= most and all(check(v) for v in value)
    )


def _shaped(fields: dict[str, Check]) -> Check:
    """A dict whose given fields (each optional) pass their checks."""
    return lambda value: (
        isinstance(value, dict)
        and all(check(value[name]) for name, check in fields.items() if name in value)
    )


def _required(fields: dict[str, Check], *names: str) -> Check:
    """As `_shaped`, with `names` (all the fields, when none is named) present too."""
    shaped, needed = _shaped(fields), names or tuple(fields)
    return lambda value: shaped(value) and all(name in value for name in needed)


SUMMARY = _shaped(
    {
        "campaign": _name,
        "finished": lambda v: isinstance(v, bool),
        "at": _optional(_number),
        "odd_workers": _list_of(_name, MAX_WORKERS),
        **{
            name: _optional(_count)
            for name in (
                "games_done",
                "running",
                "queued",
                "clusters",
                "clusters_finished",
                "workers",
                "slots",
                "games_per_hour",
                "eta_s",
                "eta_budget_s",
                "rejected",
                "reissued",
            )
        },
    }
)
FORMATION = _required(
    {
        "formation": _name,
        "status": _name,
        "games": _count,
        "n": _count,
        "k": _count,
        "mean": _share,
        "hdi": lambda v: isinstance(v, list) and len(v) == 2 and all(_share(x) for x in v),
        "alpha": _positive,
        "beta": _positive,
    }
)
CLUSTER = _required(
    {
        "cluster": _name,
        "formations": _list_of(FORMATION, MAX_LISTED),
        "association": _optional(
            _required({"formation": _name, "reason": _text, "games": _count}, "formation")
        ),
        "decided": _list_of(
            _shaped({"better": _name, "worse": _name, "verdict": _name}), MAX_LISTED
        ),
    },
    "formations",
)
ODD = _required(
    {
        **{name: _name for name in ("worker", "cluster", "formation", "opponent", "direction")},
        "games": _count,
        "rate": _share,
        "others_rate": _share,
        "log_evidence": _number,
        "threshold": _count,
    }
)
"""One pairing a worker is flagged odd on (`common/stats/odd_workers.OddWorker.to_json`)."""
WORKER = _shaped(
    {
        "worker": _name,
        "odd": _list_of(ODD, MAX_LISTED),
        "refused": _text,
        "alive": lambda v: isinstance(v, bool),
        "state": _optional(_name),
        "slots": _optional(_count),
        "done": _optional(_count),
        "corners": _optional(_count),
        "running": _list_of(_name, MAX_SLOTS),
        "last_seen_s": _optional(_count),
    }
)
WORKER_STATE = _shaped({"worker": _name, "state": _optional(_name), "spooled": _optional(_count)})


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
    kind, check = _kind(key, keys)
    if check is None or not check(body):
        log.info("monitor: ignored a progress sample on %s: not a %s's shape", key, kind)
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


def _kind(key: str, keys: Keys) -> tuple[str, Check | None]:
    if key == keys.progress_summary:
        return "summary", SUMMARY
    if key.startswith(f"{keys.prefix}/progress/cluster/"):
        return "cluster", CLUSTER
    if key.startswith(f"{keys.prefix}/progress/worker-state/"):
        return "worker state", WORKER_STATE
    if key.startswith(f"{keys.prefix}/progress/worker/"):
        return "worker", WORKER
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
