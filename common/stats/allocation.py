"""Which formation plays the next games: blocks (the paper), Top-Two Thompson sampling, or
balanced.

blocks: every active formation plays M games per round, and formations are compared
only between rounds, as in the paper's experiments (M = 10 or 60).

top-two (Russo 2016, "Simple Bayesian algorithms for best arm identification"): draw a
success rate for each active formation from its posterior; with probability beta play
the formation whose draw is highest (the leader), otherwise play a challenger: the
highest of a fresh draw that is not led by the same formation (with two formations in,
that is the other one). Over time each formation
gets close to the share of games that identifies the best one fastest, instead of the
equal share that blocks give. Randomness comes only from the generator passed in.

balanced: each next game to the active formation with the fewest games so far (folded
and in flight), the first by name among equals: the equal games that the odds rule
pairs, without waiting for a round to come back.

`next_games` is the one entry: the coordinator's planner asks it for one cluster, the
simulator for all its runs at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.bounds import check_at_least_one, check_open_unit
from cornerfarm.common.stats.policy import Allocation

CHALLENGER_REDRAWS = 64
"""Fresh draws tried for a challenger before taking the runner-up of the last draw."""


def opponent_turn(game: ArrayLike, opponents: int) -> NDArray[np.intp]:
    """Which of a cluster's `opponents` (in the cluster's order, those the formation can
    play) a formation's `game`-th game (from 0, in issue order) is against: they take
    turns. So every formation's j-th game meets the same opponent, which the odds rule's
    pairs and GLR's rounds rely on; the coordinator and the simulator both ask here."""
    if opponents < 1:
        raise InvalidInputError(f"a formation needs an opponent to play, got {opponents}")
    return np.asarray(game, dtype=np.intp) % opponents


def next_games(
    allocation: Allocation,
    games: ArrayLike,
    a: ArrayLike,
    b: ArrayLike,
    active: ArrayLike,
    count: ArrayLike,
    beta: float,
    rng: np.random.Generator,
) -> NDArray[np.intp]:
    """(runs, max count): the formation of each of the next `count[r]` games of run r, in
    issue order; -1 past a run's count.

    All arrays are (runs, K) over the formations in name order: `games` so far (folded
    and in flight), the Beta posterior `a`, `b`, and `active`, those still in. Blocks give
    the active formations one game each in turn (a round is `block_games` times their
    number); Top-Two draws from `rng` with leader probability `beta`; balanced fills the
    fewest games first.
    """
    active = np.array(active, dtype=bool, ndmin=2)
    count = np.broadcast_to(np.asarray(count, dtype=np.int64), active.shape[:1])
    if (count < 0).any():
        raise InvalidInputError(f"count must be non-negative, got {count.min()!r}")
    size = int(count.max(initial=0))
    if size and not active[count > 0].any(axis=1).all():
        raise InvalidInputError(f"{allocation} needs at least one active formation per run")
    if allocation == Allocation.BLOCKS:
        order = np.argsort(~active, axis=1, kind="stable")  # the active ones first, by name
        turn = np.arange(size)[None, :] % np.maximum(active.sum(axis=1), 1)[:, None]
        picks = np.take_along_axis(order, turn, axis=1)
    elif allocation == Allocation.BALANCED:
        picks = balanced_picks(games, active, size)
    elif (active.sum(axis=1) <= 1).all() or size == 0:  # nothing to draw between
        picks = np.repeat(np.argmax(active, axis=1)[:, None], size, axis=1)
    else:
        a = np.array(a, dtype=float, ndmin=2)
        b = np.array(b, dtype=float, ndmin=2)
        rows = np.repeat(np.arange(active.shape[0]), size)
        picks = top_two_many(a[rows], b[rows], active[rows], beta, rng)
        picks = picks.reshape(active.shape[0], size)
    return np.where(np.arange(size)[None, :] < count[:, None], picks, -1).astype(np.intp)


def blocks_schedule(active: Sequence[str], block_games: int) -> tuple[str, ...]:
    """One round of the paper: `block_games` games for every active formation, in turn."""
    check_at_least_one("block_games", block_games)
    return tuple(name for _ in range(block_games) for name in active)


def balanced_picks(games: ArrayLike, active: ArrayLike, count: int) -> NDArray[np.intp]:
    """(runs, count) formations of the next `count` games of each run, fewest games first.

    `games` and `active` are (runs, K): games so far (folded and in flight) and the
    formations still in; ties go to the lower index (the first by name)."""
    games = np.array(games, dtype=np.int64, ndmin=2)
    active = np.array(active, dtype=bool, ndmin=2)
    if count < 0:
        raise InvalidInputError(f"count must be non-negative, got {count!r}")
    if not active.any(axis=1).all():
        raise InvalidInputError("balanced needs at least one active formation per run")
    load = np.where(active, games, np.iinfo(np.int64).max)
    picks = np.zeros((games.shape[0], count), dtype=np.intp)
    rows = np.arange(games.shape[0])
    for c in range(count):
        pick = np.argmin(load, axis=1)
        picks[:, c] = pick
        load[rows, pick] += 1
    return picks


def top_two_draws(
    a: ArrayLike,
    b: ArrayLike,
    active: ArrayLike,
    beta: float,
    rng: np.random.Generator,
    count: int,
) -> NDArray[np.intp]:
    """Indices of the formations to play `count` games, drawn by Top-Two Thompson sampling.

    `a`, `b` have the Beta posterior of every formation, `active` marks those still in.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    active = np.asarray(active, dtype=bool)
    check_open_unit("top_two_beta", beta)
    if count < 0:
        raise InvalidInputError(f"count must be non-negative, got {count!r}")
    choices = np.flatnonzero(active)
    if choices.size == 0:
        raise InvalidInputError("top-two needs at least one active formation, got none")
    if choices.size == 1 or count == 0:
        return np.full(count, choices[0], dtype=np.intp)
    # The `count` draws are independent: take them all at once, as rows.
    shape = (count, choices.size)
    picks = top_two_many(
        np.broadcast_to(a[choices], shape),
        np.broadcast_to(b[choices], shape),
        np.ones(shape, dtype=bool),
        beta,
        rng,
    )
    return choices[picks].astype(np.intp)


def top_two_many(
    a: NDArray,
    b: NDArray,
    active: NDArray,
    beta: float,
    rng: np.random.Generator,
) -> NDArray[np.intp]:
    """One Top-Two choice per row of (runs, formations) arrays, for simulations."""
    masked = np.where(active, rng.beta(a, b), -np.inf)
    leader = np.argmax(masked, axis=1)
    choice = leader.copy()
    want = rng.random(a.shape[0]) >= beta
    count = active.sum(axis=1)
    # With two formations in, re-drawing until the other one leads ends on the other one:
    # take it at once (the same distribution, without the re-draws).
    pair = np.flatnonzero(want & (count == 2))
    if pair.size:
        others = active[pair].copy()
        others[np.arange(pair.size), leader[pair]] = False
        choice[pair] = np.argmax(others, axis=1)
    pending = want & (count > 2)
    for _ in range(CHALLENGER_REDRAWS):
        if not pending.any():
            break
        idx = np.flatnonzero(pending)
        draw = np.where(active[idx], rng.beta(a[idx], b[idx]), -np.inf)
        best = np.argmax(draw, axis=1)
        found = best != leader[idx]
        choice[idx[found]] = best[found]
        pending[idx[found]] = False
    if pending.any():
        idx = np.flatnonzero(pending)
        draw = np.where(active[idx], rng.beta(a[idx], b[idx]), -np.inf)
        draw[np.arange(idx.size), leader[idx]] = -np.inf
        choice[idx] = np.argmax(draw, axis=1)
    return choice
