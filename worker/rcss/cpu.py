"""What a real game's CPU went to: its processes in all, and by role (for the benchmarks,
`--slots auto` and the provenance of every result)."""

from __future__ import annotations

import resource
from collections.abc import Mapping
from typing import Any


def cpu_split(
    by_label: Mapping[str, float], server_label: str, trainer_s: float
) -> dict[str, float]:
    """CPU seconds by role from the seconds of each process (`ProcessGroup.cpu_s`): the
    trainer (the game's own thread: it judges every cycle), rcssserver, the 22 players
    and the two online coaches."""
    split = {"players": 0.0, "rcssserver": 0.0, "coaches": 0.0, "trainer": trainer_s}
    for label, seconds in by_label.items():
        if label == server_label:
            role = "rcssserver"
        elif label.endswith(" coach"):
            role = "coaches"
        else:
            role = "players"
        split[role] += seconds
    return {role: round(seconds, 3) for role, seconds in split.items()}


def game_cpu_s(provenance: Mapping[str, Any]) -> float:
    """CPU seconds a game cost: its processes (server, players, coaches) and its trainer."""
    return float(provenance.get("cpu_s", 0.0)) + float(provenance.get("trainer_cpu_s", 0.0))


def children_cpu() -> float:
    """CPU seconds of this process's reaped children so far (user + system)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime
