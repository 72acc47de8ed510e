"""The odds rule: formations compared game pair by game pair, with a proven error bound.

Formation a's j-th game (in the order games were issued) is paired with formation b's
j-th game. Given the pair's total successes t, a's successes follow Fisher's noncentral
hypergeometric distribution, whose one parameter is the odds ratio
u = [p_a / (1 - p_a)] / [p_b / (1 - p_b)]: the rates' common level drops out (Wald 1947,
"Sequential Analysis", ch. 6, compares two binomials on the odds ratio of paired draws;
the conditional distribution given a 2x2 table's margins is Fisher's, 1935). The
evidence that a is better is a likelihood ratio of that conditional law, mixed over a
grid of log odds ratios; it is a test supermartingale when a is not better, so Ville's
inequality bounds its chance of ever passing 1/delta' (`odds_threshold` has the proof).

Why not the GLR's mixtures: the GLR's proven threshold pays for two unknown rates,
about 0.5 log n nats each (3.5-4.5 nats at 1,000-5,000 corner kicks), while the
conditional law has one parameter and the grid's mixture costs about 2 nats at the
stopping time (a Laplace estimate, not a bound). At equal games and u = 1 the
conditional law's information about log u equals the two binomials'. Its price: a game
counts only once the other formation's game of the same rank is in, so it wants equal
games (`allocation: balanced`).

Everything is an array over runs so that the simulator decides thousands of clusters at
once; the planner's cluster is one run. Pure: no I/O.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.bounds import check_game_pairs, check_open_unit
from cornerfarm.common.stats.policy import Goal, wrong_pairs

LOG_ODDS_GRID = np.exp(np.linspace(math.log(0.05), math.log(4.0), 64))
"""|log odds ratio| of the mixture's alternatives, log-spaced 0.05-4 (each weighs 1/64).

0.05 is a difference of 0.01 at rates near 0.2, which needs more games than a campaign's
budget to tell; 4 is a rate of 0.45 against 0.01. Outside the grid the test still
decides (the nearest point's likelihood ratio keeps growing), only later."""
LOG_WEIGHT = -math.log(LOG_ODDS_GRID.size)
LOOKUP_KICKS = 200
"""Games up to this many corner kicks are read from a table built once per pair of game
sizes; larger ones (a campaign allows 10,000) are computed table by table."""

Floats = NDArray[np.float64]
Ints = NDArray[np.int64]


def odds_threshold(delta: float, formations: int, goal: Goal) -> float:
    """log(U / delta): the log evidence that decides a pair, U = `policy.wrong_pairs`.

    Theorem. Let a cluster's formations have rates mu_1..mu_K; let every game have the
    campaign's corner kicks n, fixed in advance (its size must not depend on any result:
    with the j-th game of one formation sized from the j-th of another, a table's
    evidence has a mean above 1), and its successes Binomial(n, mu_a), independent of
    other games, its kicks independent of one another (`Unit.KICK`; for games whose kicks
    share something, `game_odds.py`); let which formation plays each new game depend only
    on results folded before (and the coordinator's own randomness), and let whether a
    game is abandoned not depend on its successes. If a pair
    (a, b) is decided "a better" only when log E+_ab >= log(U / delta), then with
    probability at least 1 - delta: (goal best) a best formation b, fixed in advance by
    the rates, is never retired, so a cluster that ends decided names a formation with
    the highest rate; (goal ranking) no decided order puts a lower rate above a higher
    one. Results may be folded in any order.

    What it does not say. "Highest" is among the formations not blocked (a blocked
    formation's decisions are dropped). At the budget the ranking by posterior mean is
    named, with no such guarantee (b is then among the formations not retired). Under
    goal best a decision between two other formations is wrong with probability at most
    delta / U each, with no joint guarantee: goal ranking gives that. With several
    opponents in a cluster the k-th game of every formation is against the same
    opponent, so a table pairs games against one opponent, and the rates are per
    opponent: the statement holds when b is best against each.

    Proof. (1) Each formation's games, taken in issue order, are an independent sequence
    of draws: the joint law of choices and results is the same as when each formation's
    results are drawn in advance and its j-th issued game takes the j-th draw (the
    "stack of rewards" model, Lattimore & Szepesvari 2020, "Bandit Algorithms", 4.6). So
    the tables T_j = (a's j-th game, b's j-th game) are independent over j. (2) Given
    the table's margins (n_a, n_b, t), a's successes x have the law
    P_theta(x) = C(n_a, x) C(n_b, t - x) e^(theta x) / sum_y C(n_a, y) C(n_b, t - y)
    e^(theta y), theta = log u: the common factor of the two binomials cancels. (3) For
    theta' > 0, r_j = P_theta'(x_j) / P_0(x_j) is increasing in x_j; the family has a
    monotone likelihood ratio in x, so when mu_a <= mu_b (theta <= 0) x_j is
    stochastically no larger than at theta = 0 (Lehmann & Romano 2005, "Testing
    Statistical Hypotheses", Lemma 3.4.2) and E[r_j | margins] <= E_0[r_j] = 1. (4) So the
    products prod_{j <= J} r_j(theta'), and their mixture E+_J over the grid (weights
    summing to 1), are non-negative supermartingales in J starting at 1; by Ville's
    inequality (1939) P(sup_J E+_J >= U / delta) <= delta / U. The coordinator looks at
    E+_J only for J up to the first game not yet folded, so whatever it looks at, and
    when, a wrong "a better" needs that event. (5) goal ranking: a union bound over the
    K(K-1)/2 pairs with different rates (only one side of each can be wrong; pairs of
    equal rates may be ordered either way). goal best: fix a best formation b (by the
    true rates). If the named formation's rate is not the highest, b was retired, so a
    test "j better than b" fired for some j != b; mu_j <= mu_b, so that test's null
    (theta <= 0, equality included) holds. There are K - 1 such tests; a union bound
    gives delta: P(b is ever retired) <= delta. A cluster is decided when exactly one
    formation is not retired (`judge.Board.finished`), and that one is then b.
    """
    check_open_unit("delta", delta)
    return math.log(wrong_pairs(formations, goal) / delta)


@functools.lru_cache(maxsize=64)
def _lookup(na: int, nb: int) -> Floats:
    """(t, x, side, grid) log likelihood ratio of x given the margins (na, nb, t).

    side 0: theta = +grid (evidence that a is better); side 1: theta = -grid. Cells of an
    impossible x are 0 (never read)."""
    t = np.arange(na + nb + 1)[:, None]
    x = np.arange(na + 1)[None, :]
    y = t - x
    possible = (y >= 0) & (y <= nb)
    log_w = _log_choose(na, x) + _log_choose(nb, np.clip(y, 0, nb))
    log_w = np.where(possible, log_w, -np.inf)
    theta = np.concatenate([LOG_ODDS_GRID, -LOG_ODDS_GRID])  # (2G,)
    tilted = log_w[:, :, None] + theta[None, None, :] * x[:, :, None]
    log_norm = special.logsumexp(tilted, axis=1) - special.logsumexp(log_w, axis=1)[:, None]
    llr = theta[None, None, :] * x[:, :, None] - log_norm[:, None, :]
    llr = np.where(possible[:, :, None], llr, 0.0)
    return llr.reshape(na + nb + 1, na + 1, 2, LOG_ODDS_GRID.size)


def _log_choose(n: int, k: NDArray) -> Floats:
    return special.gammaln(n + 1) - special.gammaln(k + 1) - special.gammaln(n - k + 1)


def table_llr(na: ArrayLike, ka: ArrayLike, nb: ArrayLike, kb: ArrayLike) -> Floats:
    """(m, 2, G): each table's log likelihood ratio at every alternative of the grid."""
    na, ka, nb, kb = (np.atleast_1d(np.asarray(v, dtype=np.int64)) for v in (na, ka, nb, kb))
    if not (na.shape == ka.shape == nb.shape == kb.shape):
        raise InvalidInputError("a table needs n and k of both formations, of one length each")
    check_game_pairs(na, ka, nb, kb, least=0)
    small = (na <= LOOKUP_KICKS) & (nb <= LOOKUP_KICKS)
    if small.all() and na.size and (na == na[0]).all() and (nb == nb[0]).all():
        return _lookup(int(na[0]), int(nb[0]))[ka + kb, ka]  # games of one size
    out = np.zeros((na.size, 2, LOG_ODDS_GRID.size))
    sizes = np.stack([na, nb], axis=1)
    for size in np.unique(sizes[small], axis=0):
        rows = np.flatnonzero((sizes == size).all(axis=1))
        out[rows] = _lookup(int(size[0]), int(size[1]))[ka[rows] + kb[rows], ka[rows]]
    for row in np.flatnonzero(~small):
        out[row] = _one_table(int(na[row]), int(ka[row]), int(nb[row]), int(kb[row]))
    return out


def _one_table(na: int, ka: int, nb: int, kb: int) -> Floats:
    """(2, G): one table's log likelihood ratios, computed directly."""
    t = ka + kb
    x = np.arange(max(0, t - nb), min(na, t) + 1)
    log_w = _log_choose(na, x) + _log_choose(nb, t - x)
    theta = np.concatenate([LOG_ODDS_GRID, -LOG_ODDS_GRID])
    log_norm = special.logsumexp(log_w[:, None] + theta[None, :] * x[:, None], axis=0)
    llr = theta * ka - (log_norm - special.logsumexp(log_w))
    return llr.reshape(2, LOG_ODDS_GRID.size)


@dataclass
class PairEvidence:
    """The odds rule's evidence on every pair of R runs over K formations (mutable).

    Pairs are in `itertools.combinations(range(K), 2)` order; `llr[r, p, side, g]` sums
    the tables' log likelihood ratios at alternative g (side 0: the pair's first
    formation better, side 1: the second), `tables[r, p]` the game pairs summed."""

    llr: Floats
    tables: Ints

    @classmethod
    def empty(cls, runs: int, formations: int) -> PairEvidence:
        pairs = formations * (formations - 1) // 2
        return cls(
            np.zeros((runs, pairs, 2, LOG_ODDS_GRID.size)),
            np.zeros((runs, pairs), dtype=np.int64),
        )

    @classmethod
    def of_series(cls, series: Sequence[Sequence[tuple[int, int]]]) -> PairEvidence:
        """One run's evidence from each formation's (n, k) games in issue order."""
        evidence = cls.empty(1, len(series))
        for p, (i, j) in enumerate(itertools.combinations(range(len(series)), 2)):
            count = min(len(series[i]), len(series[j]))
            if count == 0:
                continue
            a = np.asarray(series[i][:count], dtype=np.int64).reshape(count, 2)
            b = np.asarray(series[j][:count], dtype=np.int64).reshape(count, 2)
            evidence.llr[0, p] = table_llr(a[:, 0], a[:, 1], b[:, 0], b[:, 1]).sum(axis=0)
            evidence.tables[0, p] = count
        return evidence

    def add(
        self,
        rows: NDArray[np.intp],
        pair: int,
        na: ArrayLike,
        ka: ArrayLike,
        nb: ArrayLike,
        kb: ArrayLike,
    ) -> None:
        """Fold one more game pair into `pair` of each of `rows`."""
        if len(rows) == 0:
            return
        self.llr[rows, pair] += table_llr(na, ka, nb, kb)
        self.tables[rows, pair] += 1

    def log_evidence(self, rows: NDArray[np.intp], pair: int) -> Floats:
        """(len(rows), 2): log E+ and log E- of `pair`, the mixtures over the grid."""
        return special.logsumexp(self.llr[rows, pair], axis=-1) + LOG_WEIGHT


def odds_codes(log_evidence: Floats, threshold: float) -> NDArray[np.int8]:
    """Verdict codes (1 the first better, -1 the second, 0 undecided) from `log_evidence`."""
    first = log_evidence[:, 0] >= threshold
    second = (log_evidence[:, 1] >= threshold) & (log_evidence[:, 1] > log_evidence[:, 0])
    return np.where(second, -1, np.where(first, 1, 0)).astype(np.int8)


def pair_index(i: int, j: int, formations: int) -> int:
    """The position of the pair (i < j) in `itertools.combinations(range(K), 2)`."""
    return i * formations - i * (i + 1) // 2 + (j - i - 1)
