"""A team's defence as positions: pooled over its corners and compressed to equal masses.

A team's defence is the set of its defenders' positions at the kicks it defended, in the
canonical corner frame, pooled over its corners: each corner weighs the same and splits
its weight evenly among the players it had on the field. The distance between two teams
is the optimal-transport (Wasserstein-1, Euclidean ground) distance between these two
measures: the mean distance, in metres per defender, that players must move to turn one
defence into the other. No block edge enters it: a defence shifted by d metres is
exactly d from itself.

Every team is first compressed to a support of a fixed number of points of equal mass
(`SUPPORT_POINTS`, or `LARGE_SET_SUPPORT` for many teams, `support_for`),
so that the distance between two supports is an assignment problem, solved exactly
(`distance.w1`). The compression is balanced bisection: the
team's mass is cut along the wider axis at the weighted median, again and again, into
cells of equal mass (a point on a cut is shared between the two sides), and each cell is
replaced by its weighted geometric median. Its error is stated, not estimated: moving
every point's mass to its cell's representative is a transport plan, so its cost
`error` bounds W1(team, support) from above, and by the triangle inequality

    |W1(a, b) - W1(support a, support b)| <= error a + error b.

Each player's positions are cut on their own when the masses allow (`compress_team`), so
the error is about how much a player's place varies from corner to corner. With 132
points a team of 1, 2, 3, 4, 6 or 12 corners of 11 players is represented exactly
(error 0). `distance.w1_exact` solves the uncompressed problem as a linear programme,
for checks and benchmarks. Numpy only: reading logs needs no scipy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cornerfarm.common.errors import InvalidInputError

MASS_TOLERANCE = 1e-9
"""Relative difference of total masses accepted as equal (float round-off): the one
tolerance of the clusters file, the block EMD and the compression."""
SUPPORT_POINTS = 132
"""Points of a compressed defence: 12 per player of an 11-player corner, so that 1, 2, 3,
4, 6 or 12 corners are represented exactly; one distance costs about 0.7 ms."""
LARGE_SET_SUPPORT = 44
"""For many teams: 4 points per player (1, 2 or 4 corners exact), about 0.03 ms a pair."""
LARGE_SET = 300
"""Teams above which `support_for` picks the smaller support (45,000 pairs at 0.7 ms)."""
_MEDIAN_STEPS = 50
_OWN_POINTS_CHECKED = 256
"""Cells up to this many points also try each of their own points as the median."""

Points = NDArray[np.float64]
"""(n, 2) positions in metres, canonical corner frame."""


@dataclass(frozen=True)
class Support:
    """A compressed defence: `points` of equal mass, and its stated compression error."""

    points: Points
    error: float
    """Metres per defender: an upper bound on W1(the team's positions, this support)."""

    def __post_init__(self) -> None:
        if self.points.ndim != 2 or self.points.shape[1] != 2 or len(self.points) == 0:
            raise InvalidInputError(
                f"a defence's support must be a non-empty list of (x, y), got {self.points.shape}"
            )
        if not np.all(np.isfinite(self.points)):
            raise InvalidInputError("a defence's support must hold finite positions")


def support_for(teams: int) -> int:
    """The support size for clustering `teams` teams (a heuristic of speed: see
    `SUPPORT_POINTS` and `LARGE_SET`)."""
    return SUPPORT_POINTS if teams <= LARGE_SET else LARGE_SET_SUPPORT


@dataclass(frozen=True)
class Pooled:
    """A team's defenders over its corners: positions, masses, and whose they are."""

    points: Points
    weights: NDArray
    """Each corner weighs 1 / C, split evenly among the players it had on the field."""
    players: NDArray
    """The uniform number of each position's player (for the compression's cells)."""


def pooled(
    corners: Sequence[Sequence[tuple[float, float]]],
    players: Sequence[Sequence[int]] | None = None,
) -> Pooled:
    """The positions of many corners, their masses and players (corners without a
    player on the field are left out)."""
    numbers = players if players is not None else [range(len(c)) for c in corners]
    played = [(c, u) for c, u in zip(corners, numbers, strict=True) if len(c)]
    if not played:
        raise InvalidInputError("no defended corner kick with a player on the field")
    for c, u in played:
        if len(c) != len(u):
            raise InvalidInputError("each position needs its player's uniform number")
    points = np.array([p for c, _ in played for p in c], dtype=float).reshape(-1, 2)
    weights = np.concatenate([np.full(len(c), 1.0 / (len(c) * len(played))) for c, _ in played])
    unums = np.array([n for _, u in played for n in u], dtype=np.int64)
    return Pooled(points, weights, unums)


def compress_team(team: Pooled, size: int = SUPPORT_POINTS) -> Support:
    """`compress` with each player's positions in cells of their own when the masses
    allow it (every player of every corner on the field: a player weighs 1/11)."""
    return compress(team.points, team.weights, size, team.players)


def compress(
    points: Points,
    weights: NDArray,
    size: int = SUPPORT_POINTS,
    groups: NDArray | None = None,
) -> Support:
    """Balanced bisection into `size` cells of equal mass (see the module docstring).

    `groups` (one label per point): when every group's mass is a whole number of cells,
    each group is cut on its own, so that no cell mixes two groups (a heuristic that
    makes the stated error small: a player stands at about the same place at every
    corner). The error is the cost of the cells actually made either way."""
    points = np.asarray(points, dtype=float)
    weights = np.asarray(weights, dtype=float)
    if size < 1:
        raise InvalidInputError(f"a support needs at least one point, got {size}")
    if len(points) == 0 or len(points) != len(weights) or np.any(weights < 0):
        raise InvalidInputError("compress needs as many non-negative weights as points")
    total = float(weights.sum())
    if total <= 0 or not np.all(np.isfinite(points)):
        raise InvalidInputError("compress needs finite points with a positive total mass")
    mass = weights * (size / total)
    cells: list[tuple[Points, NDArray]] = []
    for members, count in _group_cells(mass, groups):
        _bisect(points[members], mass[members], count, cells)
    representatives, costs = geometric_medians(cells)
    return Support(representatives, float(costs.sum()) / size)


def _group_cells(mass: NDArray, groups: NDArray | None) -> list[tuple[NDArray[np.intp], int]]:
    """(members, cells) per group when each group holds a whole number of cells; else one
    group of everything."""
    everything = [(np.arange(len(mass)), round(float(mass.sum())))]
    if groups is None:
        return everything
    labels = np.asarray(groups)
    out = []
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        cells = float(mass[members].sum())
        if round(cells) < 1 or abs(cells - round(cells)) > 1e-6:
            return everything
        out.append((members, round(cells)))
    return out


def _bisect(points: Points, mass: NDArray, cells: int, out: list[tuple[Points, NDArray]]) -> None:
    """Cut `points` (total mass `cells`, one unit per cell) into `cells` cells of mass 1."""
    keep = mass > MASS_TOLERANCE
    points, mass = points[keep], mass[keep]
    if cells == 1:
        out.append((points, mass))
        return
    spread = points.max(axis=0) - points.min(axis=0)
    axis = 0 if spread[0] >= spread[1] else 1
    order = np.lexsort((points[:, 1 - axis], points[:, axis]))
    points, mass = points[order], mass[order]
    left_cells = cells // 2
    cumulative = np.cumsum(mass)
    cut = int(np.searchsorted(cumulative, left_cells - MASS_TOLERANCE))
    cut = min(cut, len(points) - 1)
    before = float(cumulative[cut - 1]) if cut else 0.0
    share = min(max(left_cells - before, 0.0), float(mass[cut]))
    left_mass = np.append(mass[:cut], share)
    right_mass = np.concatenate(([mass[cut] - share], mass[cut + 1 :]))
    _bisect(points[: cut + 1], left_mass, left_cells, out)
    _bisect(points[cut:], right_mass, cells - left_cells, out)


def geometric_medians(cells: Sequence[tuple[Points, NDArray]]) -> tuple[Points, NDArray]:
    """Each cell's point minimising its mass-weighted sum of distances, and that sum.

    Weiszfeld's iteration from the centroid, all cells at once (cells padded with
    massless points); in cells of up to `_OWN_POINTS_CHECKED` points, a cell's own
    point is taken instead when it does better. The sums are exact for the points
    returned, whatever their quality, so the stated error stays a bound."""
    width = max(len(c) for c, _ in cells)
    points = np.zeros((len(cells), width, 2))
    mass = np.zeros((len(cells), width))
    for index, (cell, weights) in enumerate(cells):
        points[index, : len(cell)] = cell
        mass[index, : len(cell)] = weights
    guess = np.einsum("cw,cwd->cd", mass, points) / mass.sum(axis=1)[:, None]
    for _ in range(_MEDIAN_STEPS):
        distance = np.hypot(*np.moveaxis(points - guess[:, None, :], 2, 0))
        inverse = np.where(mass > 0, mass / np.maximum(distance, 1e-12), 0.0)
        step = np.einsum("cw,cwd->cd", inverse, points) / inverse.sum(axis=1)[:, None]
        moved = np.hypot(*(step - guess).T)
        guess = step
        if moved.max() < 1e-9:
            break

    def cost(at: Points) -> NDArray:
        return (mass * np.hypot(*np.moveaxis(points - at[:, None, :], 2, 0))).sum(axis=1)

    if width <= _OWN_POINTS_CHECKED:  # else memory would grow with the square of a cell
        between = np.hypot(*np.moveaxis(points[:, :, None, :] - points[:, None, :, :], 3, 0))
        own = (mass[:, :, None] * between).sum(axis=1)  # own[c, j]: cell c's cost at point j
        own = np.where(mass > 0, own, np.inf)
        best = points[np.arange(len(cells)), np.argmin(own, axis=1)]
        take = cost(best) < cost(guess)
        guess[take] = best[take]
    return guess, cost(guess)
