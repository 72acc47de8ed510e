"""What is decided after these counts: the one decision step of the Learner.

The coordinator's planner (one cluster at a time), `cornerfarm validate` and the decision
benchmark (thousands of simulated campaigns at once) all decide through `decide`, so a
figure measured on simulations is a figure of the engine that decides a real campaign.
Everything works on arrays of R runs over K formations; the planner is R = 1.

A `Board` holds the decided pairs of every run. One step compares every open pair once,
in name order (columns are sorted by name), keeping the decisions consistent:

- goal best: a pair is open while neither formation is retired (decided worse than some
  formation); the run is finished when one formation is left.
- goal ranking: a pair is open while no chain of decided pairs orders it (A > B > C
  settles A > C); the run is finished when every pair is settled.

At "equal" the policy's tie-break says which counts as better (`compare.first_wins_tie`:
the smaller posterior variance, the paper's, or the higher mean). Rankings put a
formation after every formation decided better than it (directly or through others),
then order by posterior mean, smaller variance breaking ties, then name.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cornerfarm.common.stats.beta import mean_variance
from cornerfarm.common.stats.compare import EQUAL, GREATER, LESS, first_wins_tie, verdict_codes
from cornerfarm.common.stats.odds import PairEvidence
from cornerfarm.common.stats.policy import DecisionPolicy, Goal

Bools = NDArray[np.bool_]
Counts = NDArray[np.int64]


@dataclass
class Board:
    """The decided pairs of R runs over K formations (mutable: `decide` adds to it)."""

    better: Bools
    """(R, K, K): better[r, i, j] when run r decided formation i better than j."""
    equal: Bools
    """(R, K, K): that decision was "equal", the tie broken by the variance rule."""

    @classmethod
    def empty(cls, runs: int, formations: int) -> Board:
        shape = (runs, formations, formations)
        return cls(np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool))

    @property
    def formations(self) -> int:
        return int(self.better.shape[1])

    def retired(self) -> Bools:
        """(R, K): formations decided worse than some other."""
        return self.better.any(axis=1)

    def above(self) -> Bools:
        """(R, K, K): above[r, i, j] when i is better than j directly or through others."""
        closure = self.better.copy()
        for m in range(self.formations):
            closure |= closure[:, :, m, None] & closure[:, None, m, :]
        return closure

    def active(self, goal: Goal) -> Bools:
        """(R, K): formations still playing: not retired (best), or in an unsettled pair."""
        if goal == Goal.BEST:
            return ~self.retired()
        above = self.above()
        open_ = ~(above | above.transpose(0, 2, 1))
        open_ &= ~np.eye(self.formations, dtype=bool)
        return open_.any(axis=2)

    def finished(self, goal: Goal) -> Bools:
        """(R,): runs whose goal is reached (a single formation is always finished)."""
        count = self.active(goal).sum(axis=1)
        if self.formations == 1:
            return np.ones(count.shape, dtype=bool)
        return (count == 0) | ((count == 1) if goal == Goal.BEST else False)


def decide(
    board: Board,
    n: Counts,
    k: Counts,
    policy: DecisionPolicy,
    rows: NDArray[np.intp] | None = None,
    exact: bool = False,
    formations: int | None = None,
    evidence: PairEvidence | None = None,
) -> list[tuple[int, int, int, int]]:
    """Compare the open pairs of the runs `rows` (all by default) and record the verdicts.

    `n`, `k` are (R, K) corner kicks and successes. Returns the new decisions in the order
    they were taken, as (run, better, worse, verdict code GREATER or EQUAL). `exact`: the
    paper rule without its fast path (the planner's choice; see `compare.paper_codes`).
    `formations`: how many the cluster has, blocked ones included (the proven
    thresholds' K); the board's by default. `evidence`: the odds rule's game pairs.
    """
    runs = np.arange(n.shape[0]) if rows is None else np.asarray(rows, dtype=np.intp)
    new: list[tuple[int, int, int, int]] = []
    if board.formations < 2 or runs.size == 0:
        return new
    kicks = n.sum(axis=1)
    arms = board.formations if formations is None else max(formations, board.formations)
    pa, pb = policy.prior
    for pair, (i, j) in enumerate(itertools.combinations(range(board.formations), 2)):
        live = runs[~_settled(board, runs, i, j, policy.goal)]
        if live.size == 0:
            continue
        log_evidence = evidence.log_evidence(live, pair) if evidence is not None else None
        codes = verdict_codes(
            policy,
            n[live, i],
            k[live, i],
            n[live, j],
            k[live, j],
            kicks[live],
            exact,
            arms,
            log_evidence,
        )
        first = codes == GREATER
        second = codes == LESS
        tie = codes == EQUAL
        if tie.any():
            wins = first_wins_tie(
                pa + k[live, i],
                pb + n[live, i] - k[live, i],
                pa + k[live, j],
                pb + n[live, j] - k[live, j],
                policy.tie_break,
            )
            first |= tie & wins
            second |= tie & ~wins
        board.better[live[first], i, j] = True
        board.better[live[second], j, i] = True
        board.equal[live[tie & first], i, j] = True
        board.equal[live[tie & second], j, i] = True
        for r, code, one in zip(live, codes, first, strict=True):
            if code != 0:
                verdict = EQUAL if code == EQUAL else GREATER
                new.append((int(r), i, j, verdict) if one else (int(r), j, i, verdict))
    new.sort(key=lambda d: d[0])  # stable: per run, in the order taken
    return new


def _settled(board: Board, runs: NDArray[np.intp], i: int, j: int, goal: Goal) -> Bools:
    """Whether the pair (i, j) needs no more comparing in each of `runs`."""
    if goal == Goal.BEST:
        retired = board.better[runs].any(axis=1)
        return retired[:, i] | retired[:, j]
    above = Board(board.better[runs], board.equal[runs]).above()
    return above[:, i, j] | above[:, j, i]


def ranking(board: Board, n: Counts, k: Counts, policy: DecisionPolicy) -> NDArray[np.intp]:
    """(R, K): each run's formations, best first (see the module's docstring)."""
    pa, pb = policy.prior
    mean, variance = mean_variance(pa + k, pb + n - k)
    dominated = board.above().sum(axis=1)
    names = np.broadcast_to(np.arange(board.formations), n.shape)
    # lexsort: the last key is the primary one.
    return np.lexsort((names, variance, -mean, dominated), axis=-1).astype(np.intp)
