"""Folds per hour over the last minutes: the one rate the summary and every worker's row
show. Pure: the fold times come in, with the clock."""

from __future__ import annotations

from collections import deque

RATE_WINDOW_S = 300.0
"""Folds older than this do not count towards a rate."""
MIN_RATE_SPAN_S = 1.0


class FoldRate:
    """The times of recent folds (and the set plays each held), and their rates."""

    def __init__(self) -> None:
        self.folds: deque[tuple[float, int]] = deque()

    def add(self, now: float, set_plays: int = 0) -> None:
        self.folds.append((now, set_plays))

    def per_hour(self, now: float) -> tuple[float, float]:
        """(games per hour, set plays per minute): the folds after the first batch, over
        the time since it. The first batch only starts the clock (a batch of folds at
        one time says nothing of a rate), and the rate falls when folds stop coming."""
        while self.folds and self.folds[0][0] < now - RATE_WINDOW_S:
            self.folds.popleft()
        if not self.folds:
            return 0.0, 0.0
        first = self.folds[0][0]
        later = [n for t, n in self.folds if t != first]
        span = max(now - first, MIN_RATE_SPAN_S)
        return 3600.0 * len(later) / span, 60.0 * sum(later) / span
