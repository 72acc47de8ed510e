"""Simulated campaigns: many clusters of known success rates, decided by the farm's step.

Each run is one cluster whose formations have known true rates. A step shares out
samples (corner kicks) by the policy's allocation, draws their outcomes, and lets
`judge.decide` (the planner's own step) judge every open pair; a run ends when its goal is
reached or at the budget. All runs advance at once as arrays, and every random draw
comes from the generator passed in, so a run is reproducible bit for bit.

A step here is a round of the planner with nothing in flight: blocks give every active
formation `per_step` samples (the planner's block of games); Top-Two shares `per_step`
samples in all by Top-Two Thompson sampling (the planner's draw of the next games).
`growth` makes steps grow with the samples so far (a step of at least t // growth
samples), which is how a farm with many games in flight looks at its counts. `unit`
makes the allocation's unit a game of `unit` corner kicks instead of one kick: blocks
give `per_step` games to every active formation, Top-Two picks the formation of each of
`per_step` games, and a step of one or two games is a farm that folds while the next
games are already being played. The odds rule judges pairs of games: each game of
`unit` kicks is one, or with `unit` = 1 a formation's kicks of one step are one.

A cluster of several opponents is `truth` of shape (R, K, S): each formation's rate
against each opponent, a formation's games taking turns among them as the coordinator
plays them (`allocation.opponent_turn`). `dispersion` > 1 draws overdispersed games: a
game's rate from a Beta around its pairing's rate, so that its successes vary
`dispersion` times the binomial variance (the kicks of one game share it), as real games
do. Both need games (`unit` > 1). GLR counts each formation's complete rounds of games
(`planner.round_counts`), as the planner does.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats import judge
from cornerfarm.common.stats.allocation import next_games, opponent_turn
from cornerfarm.common.stats.draws import game_rates
from cornerfarm.common.stats.game_odds import GameBets
from cornerfarm.common.stats.odds import PairEvidence
from cornerfarm.common.stats.policy import Allocation, DecisionPolicy, Rule, Unit

Progress = Callable[[int, int], None]
"""Called with (steps done, max_steps) after every step."""


@dataclass(frozen=True)
class Runs:
    """Where every simulated run ended."""

    n: NDArray[np.int64]
    """(R, K) samples played."""
    k: NDArray[np.int64]
    """(R, K) successes."""
    board: judge.Board
    steps: NDArray[np.int64]
    """(R,) the step at which the run reached its goal; 0 if it never did."""
    chosen: NDArray[np.intp]
    """(R,) the formation the run would be associated with (its ranking's first)."""


def simulate(
    truth: NDArray[np.float64],
    policy: DecisionPolicy,
    rng: np.random.Generator,
    per_step: int,
    max_steps: int,
    growth: int = 0,
    max_samples: int | None = None,
    exact: bool = False,
    progress: Progress | None = None,
    paths: NDArray[np.int8] | None = None,
    unit: int = 1,
    dispersion: float = 1.0,
) -> Runs:
    """Play every run of `truth` ((R, K) true rates, columns in name order, or (R, K, S)
    against S opponents) to its end.

    `paths`: (R, K, T) outcomes of each formation's corner kicks, 1 a success, played in
    order instead of drawn (so the planner can be driven along the very same sample
    paths); a run that needs more than T kicks of a formation is an error.
    """
    if per_step < 1 or max_steps < 1 or growth < 0 or unit < 1:
        raise InvalidInputError(
            f"per_step, max_steps and unit must be >= 1 and growth >= 0, got {per_step}, "
            f"{max_steps}, {unit}, {growth}"
        )
    if unit > 1 and growth:
        raise InvalidInputError("growth counts corner kicks: use it with unit = 1")
    odds_rule = policy.rule == Rule.ODDS
    if odds_rule and growth:
        raise InvalidInputError("the odds rule pairs games: use it without growth")
    rates = truth if truth.ndim == 3 else truth[:, :, None]
    if rates.ndim != 3 or rates.shape[2] < 1:
        raise InvalidInputError(f"truth is (runs, formations[, opponents]), got {truth.shape}")
    if not dispersion >= 1.0:
        raise InvalidInputError(f"dispersion is at least 1 (binomial games), got {dispersion!r}")
    if unit == 1 and (rates.shape[2] > 1 or dispersion > 1.0):
        raise InvalidInputError("several opponents and overdispersed games need games: unit > 1")
    runs, arms = rates.shape[:2]
    n = np.zeros((runs, arms), dtype=np.int64)
    k = np.zeros((runs, arms), dtype=np.int64)
    board = judge.Board.empty(runs, arms)
    steps = np.zeros(runs, dtype=np.int64)
    over = np.zeros(runs, dtype=bool)
    """Ended at the budget of samples."""
    cumulative = None
    if paths is not None:
        zero = np.zeros((runs, arms, 1), dtype=np.int64)
        cumulative = np.concatenate([zero, np.cumsum(paths, axis=2)], axis=2)
    games = None
    if unit > 1 or odds_rule:
        kind = (GameBets if policy.unit == Unit.GAME else PairEvidence) if odds_rule else None
        games = _Games(runs, arms, unit, rates.shape[2], dispersion, kind)
    for step in range(1, max_steps + 1):
        live = np.flatnonzero((steps == 0) & ~over)
        if live.size == 0:
            if progress:
                progress(max_steps, max_steps)  # every run ended early: the work is done
            break
        active = board.active(policy.goal)[live]
        plays = unit * _plays(policy, rng, n[live], k[live], active, per_step, growth, unit)
        if games is not None:
            k[live] += games.play(live, n[live], plays, rates, rng, cumulative)
        elif paths is None:
            for arm in range(arms):
                k[live, arm] += rng.binomial(plays[:, arm], rates[live, arm, 0])
        else:
            k[live] = _successes(cumulative, live, n[live] + plays)
        n[live] += plays
        evidence = games.evidence if games is not None else None
        dn, dk = (games.round_n, games.round_k) if games and policy.rule == Rule.GLR else (n, k)
        judge.decide(board, dn, dk, policy, live, exact, evidence=evidence)
        done = board.finished(policy.goal)[live]
        steps[live[done]] = step
        if max_samples is not None:
            over[live] |= ~done & (n[live].sum(axis=1) >= max_samples)
        if progress:
            progress(step, max_steps)
    chosen = judge.ranking(board, n, k, policy)[:, 0]
    return Runs(n, k, board, steps, chosen)


def _successes(
    cumulative: NDArray[np.int64], rows: NDArray[np.intp], kicks: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Successes among the first `kicks` corner kicks of each formation's path."""
    return _successes_at(cumulative, rows, kicks[:, :, None])[:, :, 0]


def _plays(
    policy: DecisionPolicy,
    rng: np.random.Generator,
    n: NDArray[np.int64],
    k: NDArray[np.int64],
    active: NDArray[np.bool_],
    per_step: int,
    growth: int,
    unit: int,
) -> NDArray[np.int64]:
    """(runs, K) samples (of `unit` kicks) each formation plays in this step."""
    grown = n.sum(axis=1) // growth if growth else np.zeros(n.shape[0], dtype=np.int64)
    count = np.maximum(per_step, grown)
    if policy.allocation == Allocation.BLOCKS:  # a round: `per` games each
        in_play = np.maximum(active.sum(axis=1), 1)
        count = np.maximum(per_step, grown // in_play) * in_play
    pa, pb = policy.prior
    picks = next_games(
        policy.allocation, n // unit, pa + k, pb + n - k, active, count, policy.top_two_beta, rng
    )
    plays = np.zeros(n.shape, dtype=np.int64)
    for arm in range(n.shape[1]):
        plays[:, arm] = np.sum(picks == arm, axis=1)
    return plays


class _Games:
    """A run's games, each of `unit` corner kicks against the opponent whose turn it is:
    drawn (or read from the paths), counted in complete rounds for GLR, and for the odds
    rule paired as they come (its evidence of `kind`, by kicks or by games).
    """

    def __init__(
        self,
        runs: int,
        arms: int,
        unit: int,
        opponents: int,
        dispersion: float,
        kind: type[PairEvidence] | type[GameBets] | None,
    ) -> None:
        self.unit = unit
        self.opponents = opponents
        self.dispersion = dispersion
        self.n = np.zeros((runs, arms, 64), dtype=np.int64)
        self.k = np.zeros((runs, arms, 64), dtype=np.int64)
        self.count = np.zeros((runs, arms), dtype=np.int64)
        self.round_n = np.zeros((runs, arms), dtype=np.int64)
        self.round_k = np.zeros((runs, arms), dtype=np.int64)
        self.part_n = np.zeros((runs, arms), dtype=np.int64)
        self.part_k = np.zeros((runs, arms), dtype=np.int64)
        self.pairs = kind is not None
        self.evidence = kind.empty(runs, arms) if kind is not None else None

    def play(
        self,
        live: NDArray[np.intp],
        n: NDArray[np.int64],
        plays: NDArray[np.int64],
        truth: NDArray[np.float64],
        rng: np.random.Generator,
        cumulative: NDArray[np.int64] | None,
    ) -> NDArray[np.int64]:
        """Play `plays` kicks per formation of the runs `live`, as games; their successes."""
        if self.unit > 1:
            per = plays // self.unit
            width = int(per.max(initial=0))
            kicks = np.where(np.arange(width)[None, None, :] < per[:, :, None], self.unit, 0)
        else:
            kicks = plays[:, :, None]
        if cumulative is None:
            turn = opponent_turn(self.count[live][:, :, None] + np.arange(kicks.shape[2]),
                                 self.opponents)  # fmt: skip
            rate = np.take_along_axis(truth[live], turn, axis=2)
            if self.dispersion > 1.0:
                rate = game_rates(rng, rate, self.dispersion, self.unit)
            won = rng.binomial(kicks, rate)
        else:
            ends = n[:, :, None] + np.cumsum(kicks, axis=2)
            at = np.concatenate([n[:, :, None], ends], axis=2)
            won = np.diff(_successes_at(cumulative, live, at), axis=2)
        self._rounds(live, kicks, won)
        if self.pairs:
            self._append(live, kicks, won)
            self._pair(live)
        else:
            self.count[live] += (kicks > 0).sum(axis=2)
        return won.sum(axis=2)

    def _rounds(
        self, live: NDArray[np.intp], kicks: NDArray[np.int64], won: NDArray[np.int64]
    ) -> None:
        """Add each game to its formation's round; a round of one game per opponent,
        once complete, goes into GLR's counts (`planner.round_counts`)."""
        played = self.count[live].copy()
        for g in range(kicks.shape[2]):
            rows, arms = np.nonzero(kicks[:, :, g] > 0)
            at = live[rows]
            self.part_n[at, arms] += kicks[rows, arms, g]
            self.part_k[at, arms] += won[rows, arms, g]
            played[rows, arms] += 1
            full = played[rows, arms] % self.opponents == 0
            done_at, done_arm = at[full], arms[full]
            self.round_n[done_at, done_arm] += self.part_n[done_at, done_arm]
            self.round_k[done_at, done_arm] += self.part_k[done_at, done_arm]
            self.part_n[done_at, done_arm] = 0
            self.part_k[done_at, done_arm] = 0

    def _append(
        self, live: NDArray[np.intp], kicks: NDArray[np.int64], won: NDArray[np.int64]
    ) -> None:
        need = int((self.count[live] + (kicks > 0).sum(axis=2)).max(initial=0))
        if need > self.n.shape[2]:
            pad = ((0, 0), (0, 0), (0, max(need, 2 * self.n.shape[2]) - self.n.shape[2]))
            self.n = np.pad(self.n, pad)
            self.k = np.pad(self.k, pad)
        for g in range(kicks.shape[2]):
            rows, arms = np.nonzero(kicks[:, :, g] > 0)
            slot = self.count[live[rows], arms]
            self.n[live[rows], arms, slot] = kicks[rows, arms, g]
            self.k[live[rows], arms, slot] = won[rows, arms, g]
            self.count[live[rows], arms] += 1

    def _pair(self, live: NDArray[np.intp]) -> None:
        """Fold every game pair both of whose games are in."""
        arms = self.count.shape[1]
        for pair, (i, j) in enumerate(itertools.combinations(range(arms), 2)):
            ready = np.minimum(self.count[:, i], self.count[:, j])
            rows = live
            while True:
                rows = rows[self.evidence.tables[rows, pair] < ready[rows]]
                if rows.size == 0:
                    break
                at = self.evidence.tables[rows, pair]
                self.evidence.add(
                    rows,
                    pair,
                    self.n[rows, i, at],
                    self.k[rows, i, at],
                    self.n[rows, j, at],
                    self.k[rows, j, at],
                )


def _successes_at(
    cumulative: NDArray[np.int64], rows: NDArray[np.intp], at: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Successes among the first `at` (runs, K, m) corner kicks of each path."""
    if at.max(initial=0) >= cumulative.shape[2]:
        raise InvalidInputError(
            f"the sample paths hold {cumulative.shape[2] - 1} corner kicks per formation, "
            f"a run needs {int(at.max())}"
        )
    return np.take_along_axis(cumulative[rows], at, axis=2)
