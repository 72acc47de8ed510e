"""How many real games one machine should run at once (`--slots auto`).

A synch-mode game with two helios-base teams keeps about 1.6 cores busy (server ~0.3,
22 players ~1.2, coaches ~0.1). Synch mode never misses a cycle, it only runs slower
when cores are short, so a little oversubscription costs nothing and fills the cores
that one game alone leaves idle: the number of games is the cores divided by the cores
a game uses, rounded up (benchmarks/bench_rcss.py measures the throughput per count).
"""

from __future__ import annotations

import math
import os

CORES_PER_GAME = 1.6
"""Cores one synch-mode game of two helios-base teams keeps busy."""


def available_cores() -> int:
    """Cores this process may run on (its affinity mask, not the machine's total)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def auto_slots(cores: int | None = None, cores_per_game: float = CORES_PER_GAME) -> int:
    """Concurrent games that keep `cores` busy: ceil(cores / cores_per_game), at least 1."""
    n = available_cores() if cores is None else cores
    if n < 1 or cores_per_game <= 0:
        return 1
    return max(1, math.ceil(n / cores_per_game - 1e-9))
