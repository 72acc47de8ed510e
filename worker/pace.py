"""How many jobs a worker keeps in hand beyond its slots: a prefetch sized by time.

A slot that ends a game waits one round trip for its next job unless a job is already
in hand. Next to real games (minutes) that wait is nothing: the prefetch is zero, a
worker leases only what it plays, and the coordinator's allocation stays as fresh as
it can be. With games shorter than a round trip a slot would idle most of the time;
keeping WINDOW_TRIPS * round_trip / game jobs per slot in hand keeps it busy, as a
sliding window covers a link's delay, and lets one round trip carry several results.
"""

from __future__ import annotations

from collections import deque

WINDOW_TRIPS = 4
"""The prefetch covers this many round trips of games."""
MAX_PREFETCH_PER_SLOT = 8
"""At most this many jobs per slot wait in hand (they were allocated before they start)."""
GAME_SMOOTHING = 0.2
"""Weight of the newest game in the moving average of game time."""
ROUND_TRIPS_KEPT = 16
"""The round trip is the fastest of the last ones: held requests (long poll) are not
the link's delay."""


class Pace:
    """Moving game time and recent round trips of one worker -> its prefetch per slot."""

    def __init__(self) -> None:
        self.game_s: float | None = None
        self.trips: deque[float] = deque(maxlen=ROUND_TRIPS_KEPT)

    def game(self, seconds: float) -> None:
        """A game took `seconds` from being handed to its slot to its answer."""
        seconds = max(seconds, 0.0)
        if self.game_s is None:
            self.game_s = seconds
        else:
            self.game_s += GAME_SMOOTHING * (seconds - self.game_s)

    def round_trip(self, seconds: float) -> None:
        self.trips.append(max(seconds, 0.0))

    def prefetch(self) -> int:
        """Jobs per slot to keep in hand besides the one playing: 0 until both are known."""
        if self.game_s is None or not self.trips:
            return 0
        trip = min(self.trips)
        if self.game_s <= 0.0:
            return MAX_PREFETCH_PER_SLOT
        return min(MAX_PREFETCH_PER_SLOT, int(WINDOW_TRIPS * trip / self.game_s))
