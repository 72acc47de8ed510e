"""The odds rule with games as the unit: game pairs compared by a bet on their difference.

The corner kicks of one game are not independent (a real game's seed draws the players'
types its corners share: real games vary about 1.3 times the binomial variance), so a
test that counts kicks as independent draws is too sure of itself. This one counts games.
Formation a's j-th game is paired with b's j-th (issue order; both against the same
opponent, as the farm plays them), and d_j = k_a / n_a - k_b / n_b is the difference of
their success fractions. Before pair j is in, a scale c_j is fixed from the pairs before
it (1.5 standard deviations of their differences, or of binomial games at their pooled
rate while there are fewer than four), and the bet g_j = clip(d_j / c_j, -1, 1) is
placed at every stake lambda of a grid: the wealth prod_j (1 + lambda g_j) grows when a
is better, and its mixture over the grid is the evidence E+ (E- with -g_j).

Theorem. Let the pairs' games be independent of one another given the choices made
before them; against each opponent o let a game of a have a success count no larger in
distribution than a game of b (stochastically: P(k_a >= x) <= P(k_b >= x) for every x),
which holds when both are binomial with rates mu_a,o <= mu_b,o, and when both are
beta-binomial with the same intra-game correlation; let the two games of a pair have the
same number of kicks (the campaign's corner kicks: every game has them); and let whether
a pair is abandoned not depend on its outcomes. Then P(E+ ever >= e^c) <= e^-c.
Deciding "a better" only when log E+ >= log(U / delta) (`odds.odds_threshold`) gives the
odds rule's guarantee (its steps (4)-(5)), whatever the games' overdispersion.

Proof. g is odd and non-decreasing in d. With X ~ a's game and Y ~ b's, independent,
and Y' an independent copy of X: Y is stochastically no smaller than Y', so
E[g(X - Y)] <= E[g(X - Y')] = 0 (X - Y' is symmetric). Given the pairs before it, c_j
and the stakes are fixed, so E[1 + lambda g_j | past] <= 1 for each lambda in [0, 1),
and each product is a non-negative supermartingale with 1 + lambda g_j > 0; so is their
mixture (weights summing to 1), and Ville's inequality (1939) bounds its chance of ever
passing e^c by e^-c. The coordinator looks only at the pairs up to the first game not
yet folded, so whatever it looks at, and when, a wrong "a better" needs that event.

Everything is an array over runs, as in `odds.PairEvidence`, with the same interface
(`log_evidence`, `add`, `tables`), so `judge.decide` and the planner take either.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from cornerfarm.common.stats.bounds import check_game_pairs

STAKES = np.exp(np.linspace(math.log(1 / 64), math.log(0.95), 32))
"""The bets' stakes lambda, log-spaced 1/64-0.95 (each weighs 1/32). The best stake for
a difference of mean m and standard deviation s is about 1.5 m / s: 0.95 is a
difference of 0.63 standard deviations a game pair, 1/64 one of 0.01."""
LOG_WEIGHT = -math.log(STAKES.size)
SCALE_SDS = 1.5
"""c_j: this many standard deviations of a pair's difference (bets beyond are capped):
of 1.0, 1.5 and 2.0 the one that decided soonest on .30 against .25 and .45 against .43,
and as soon on .05 against .02."""
MIN_PAIRS_FOR_SPREAD = 4
"""Below this many pairs the spread is that of binomial games at the pooled rate."""

Floats = NDArray[np.float64]
Ints = NDArray[np.int64]


@dataclass
class GameBets:
    """The game-unit odds evidence on every pair of R runs over K formations (mutable).

    Pairs are in `itertools.combinations(range(K), 2)` order; `log_wealth[r, p, side, s]`
    is the log wealth at stake s (side 0: the pair's first formation better, side 1: the
    second), `tables[r, p]` the game pairs bet on so far."""

    log_wealth: Floats
    tables: Ints
    sum_d: Floats
    sum_d2: Floats
    kicks: Floats
    wins: Floats

    @classmethod
    def empty(cls, runs: int, formations: int) -> GameBets:
        pairs = formations * (formations - 1) // 2
        zeros = np.zeros((runs, pairs))
        return cls(
            np.zeros((runs, pairs, 2, STAKES.size)),
            np.zeros((runs, pairs), dtype=np.int64),
            zeros.copy(),
            zeros.copy(),
            zeros.copy(),
            zeros.copy(),
        )

    @classmethod
    def of_series(cls, series: Sequence[Sequence[tuple[int, int]]]) -> GameBets:
        """One run's evidence from each formation's (n, k) games in issue order."""
        bets = cls.empty(1, len(series))
        one = np.zeros(1, dtype=np.intp)
        for p, (i, j) in enumerate(itertools.combinations(range(len(series)), 2)):
            for (na, ka), (nb, kb) in zip(series[i], series[j], strict=False):
                bets.add(one, p, [na], [ka], [nb], [kb])
        return bets

    def add(
        self,
        rows: NDArray[np.intp],
        pair: int,
        na: ArrayLike,
        ka: ArrayLike,
        nb: ArrayLike,
        kb: ArrayLike,
    ) -> None:
        """Bet on one more game pair of `pair` in each of `rows`."""
        if len(rows) == 0:
            return
        na, ka, nb, kb = (np.asarray(v, dtype=np.float64) for v in (na, ka, nb, kb))
        check_game_pairs(na, ka, nb, kb, least=1)
        scale = SCALE_SDS * self._spread(rows, pair, na, nb)  # fixed before the pair is seen
        d = ka / na - kb / nb
        bet = np.clip(d / scale, -1.0, 1.0)[:, None] * STAKES[None, :]
        self.log_wealth[rows, pair, 0] += np.log1p(bet)
        self.log_wealth[rows, pair, 1] += np.log1p(-bet)
        self.tables[rows, pair] += 1
        self.sum_d[rows, pair] += d
        self.sum_d2[rows, pair] += d * d
        self.kicks[rows, pair] += na + nb
        self.wins[rows, pair] += ka + kb

    def _spread(self, rows: NDArray[np.intp], pair: int, na: Floats, nb: Floats) -> Floats:
        """The standard deviation of the next pair's difference, from the pairs before it:
        their own spread once there are MIN_PAIRS_FOR_SPREAD (never below a quarter of
        the binomial one), else that of binomial games at their pooled rate."""
        m = self.tables[rows, pair].astype(np.float64)
        rate = (self.wins[rows, pair] + 1.0) / (self.kicks[rows, pair] + 2.0)
        binomial = rate * (1.0 - rate) * (1.0 / na + 1.0 / nb)
        mean = self.sum_d[rows, pair] / np.maximum(m, 1.0)
        seen = (self.sum_d2[rows, pair] - m * mean * mean) / np.maximum(m - 1.0, 1.0)
        variance = np.where(m >= MIN_PAIRS_FOR_SPREAD, np.maximum(seen, binomial / 4.0), binomial)
        floor = 1.0 / np.maximum(na, nb) ** 2  # a spread of at least a kick's fraction
        return np.sqrt(np.maximum(variance, floor))

    def log_evidence(self, rows: NDArray[np.intp], pair: int) -> Floats:
        """(len(rows), 2): log E+ and log E- of `pair`, the mixtures over the stakes."""
        return special.logsumexp(self.log_wealth[rows, pair], axis=-1) + LOG_WEIGHT
