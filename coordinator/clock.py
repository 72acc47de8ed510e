"""The coordinator's clock: epoch seconds that never step.

Lease terms, grace periods and throughput are durations. On the wall clock an NTP
correction or a hand-set date would make every lease look expired at once (and re-issue
every game in flight) or never expire. So the coordinator reads the wall clock once, at
start, and counts on from there with the monotonic clock: its timestamps are epoch
seconds for the ledger and the monitor, and its differences are true durations. A step
of the wall clock after the start shows as a drift of the timestamps, never as a jump.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class SteadyClock:
    """`clock()`: the wall time at construction plus the monotonic time since."""

    def __init__(
        self,
        wall: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.monotonic = monotonic
        self.origin = wall() - monotonic()

    def __call__(self) -> float:
        return self.origin + self.monotonic()
