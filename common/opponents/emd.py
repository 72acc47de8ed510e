"""Exact Earth Mover's Distance between two histograms over the same blocks.

EMD(a, b) = min over flows f >= 0 with row sums a and column sums b of
sum f_ij * d_ij, divided by the total mass (Rubner's definition): for two defending
set-ups of 11 players it is the mean distance, in metres, that a player must move to
turn one into the other.

Because the ground distance is a metric (Euclidean between block centres; checked, and
the full problem solved by HiGHS when a matrix is not one), mass that
both histograms hold in the same block stays there in some optimal flow; only the
difference a - b is transported, which leaves a small transportation problem with
disjoint supply and demand blocks. It is solved exactly by the transportation simplex
(MODI method) started from the least-cost allocation: a few pivots, each a pass over at
most 9 x 10 cells. HiGHS (scipy's linprog) solves the same problem as a fallback, and
`emd_linprog` is kept as an independent check.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_matrix, vstack

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents.distributions import MASS_TOLERANCE

MAX_PIVOTS_PER_CELL = 20
"""Pivots allowed per cell before handing the problem to HiGHS (guards degenerate cycling)."""


class GroundDistance:
    """A ground-distance matrix prepared for many EMD evaluations."""

    def __init__(self, matrix: np.ndarray | Sequence[Sequence[float]]) -> None:
        m = np.asarray(matrix, dtype=float)
        if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] == 0:
            raise InvalidInputError(f"ground distance must be a square matrix, got {m.shape}")
        if not np.all(np.isfinite(m)) or np.any(m < 0):
            raise InvalidInputError("ground distance must hold finite, non-negative numbers")
        self.matrix = m
        self.size = m.shape[0]
        self._rows = m.tolist()
        self._scale = float(m.max()) or 1.0
        self.metric = is_metric(m)
        """Whether the shortcut (shared mass stays put) is exact; else the full problem."""

    def emd(self, a: Sequence[float], b: Sequence[float]) -> float:
        """EMD between two histograms of equal total mass (see the module docstring)."""
        a_list, b_list = self._check(a, b)
        total = sum(a_list)
        if total <= 0.0:
            return 0.0
        if not self.metric:
            scale = sum(b_list) / total
            return highs_cost(a_list, [v / scale for v in b_list], self._rows) / total
        eps = MASS_TOLERANCE * total
        supply: list[float] = []
        demand: list[float] = []
        rows: list[int] = []
        cols: list[int] = []
        for k in range(self.size):
            diff = a_list[k] - b_list[k]
            if diff > eps:
                rows.append(k)
                supply.append(diff)
            elif diff < -eps:
                cols.append(k)
                demand.append(-diff)
        if not rows or not cols:
            return 0.0
        cost = [[self._rows[i][j] for j in cols] for i in rows]
        return transport_cost(supply, demand, cost, self._scale) / total

    def _check(self, a: Sequence[float], b: Sequence[float]) -> tuple[list[float], list[float]]:
        a_list = [float(v) for v in a]
        b_list = [float(v) for v in b]
        if len(a_list) != self.size or len(b_list) != self.size:
            raise InvalidInputError(
                f"histograms must have {self.size} entries (one per block), "
                f"got {len(a_list)} and {len(b_list)}"
            )
        if min(a_list) < 0 or min(b_list) < 0:
            raise InvalidInputError("histogram entries must be non-negative")
        ta, tb = sum(a_list), sum(b_list)
        if abs(ta - tb) > MASS_TOLERANCE * max(ta, tb, 1.0):
            raise InvalidInputError(
                f"histograms must have the same total mass, got {ta:.12g} and {tb:.12g}"
            )
        return a_list, b_list


def is_metric(matrix: np.ndarray) -> bool:
    """Zero diagonal, symmetric, and the triangle inequality (to round-off): what makes
    moving only the difference a - b optimal."""
    m = np.asarray(matrix, dtype=float)
    tolerance = 1e-9 * (float(m.max()) or 1.0)
    if np.any(np.abs(np.diag(m)) > tolerance) or np.any(np.abs(m - m.T) > tolerance):
        return False
    through = np.min(m[:, :, None] + m[None, :, :], axis=1)
    return bool(np.all(m <= through + tolerance))


def emd(
    a: Sequence[float], b: Sequence[float], ground: np.ndarray | Sequence[Sequence[float]]
) -> float:
    """EMD of two histograms with the given ground distance (one-off convenience)."""
    return GroundDistance(ground).emd(a, b)


def transport_cost(
    supply: list[float], demand: list[float], cost: list[list[float]], scale: float = 1.0
) -> float:
    """Minimal cost of shipping `supply` to `demand` (equal totals); transportation simplex.

    `scale` is the largest cost, used for the optimality tolerance.
    """
    p, q = len(supply), len(demand)
    order = sorted((cost[i][j], i, j) for i in range(p) for j in range(q))
    flow = _least_cost_allocation(supply, demand, order, p, q)
    tolerance = 1e-12 * scale
    adjacent = _adjacency(flow, p, q)
    for _ in range(MAX_PIVOTS_PER_CELL * p * q):
        entering = _entering_cell(flow, adjacent, cost, p, q, tolerance)
        if entering is None:
            return sum(amount * cost[i][j] for (i, j), amount in flow.items())
        _pivot(flow, adjacent, entering, p)
    return highs_cost(supply, demand, cost)


def _least_cost_allocation(
    supply: list[float], demand: list[float], order: list[tuple[float, int, int]], p: int, q: int
) -> dict[tuple[int, int], float]:
    """A basic feasible solution: p + q - 1 cells forming a spanning tree of rows and columns."""
    s, d = supply[:], demand[:]
    eps = MASS_TOLERANCE * max(sum(supply), 1.0)
    row_open, col_open = [True] * p, [True] * q
    parent = list(range(p + q))

    def find(node: int) -> int:
        while parent[node] != node:
            parent[node] = parent[parent[node]]
            node = parent[node]
        return node

    flow: dict[tuple[int, int], float] = {}
    for _, i, j in order:
        if not (row_open[i] and col_open[j]):
            continue
        amount = min(s[i], d[j])
        flow[(i, j)] = amount
        parent[find(i)] = find(p + j)
        s[i] -= amount
        d[j] -= amount
        if s[i] <= eps:
            row_open[i] = False
        if d[j] <= eps:
            col_open[j] = False
    for _, i, j in order:  # degenerate steps close a row and a column at once: add zero cells
        if len(flow) == p + q - 1:
            break
        if (i, j) not in flow and find(i) != find(p + j):
            flow[(i, j)] = 0.0
            parent[find(i)] = find(p + j)
    return flow


def _adjacency(flow: dict[tuple[int, int], float], p: int, q: int) -> list[list[int]]:
    adjacent: list[list[int]] = [[] for _ in range(p + q)]
    for i, j in flow:
        adjacent[i].append(p + j)
        adjacent[p + j].append(i)
    return adjacent


def _entering_cell(
    flow: dict[tuple[int, int], float],
    adjacent: list[list[int]],
    cost: list[list[float]],
    p: int,
    q: int,
    tolerance: float,
) -> tuple[int, int] | None:
    """The non-basic cell of most negative reduced cost, or None when the flow is optimal."""
    potential = [0.0] * (p + q)
    seen = [False] * (p + q)
    seen[0] = True
    stack = [0]
    while stack:
        node = stack.pop()
        for other in adjacent[node]:
            if not seen[other]:
                seen[other] = True
                c = cost[node][other - p] if node < p else cost[other][node - p]
                potential[other] = c - potential[node]
                stack.append(other)
    u = potential[:p]
    v = potential[p:]
    best, entering = -tolerance, None
    for i in range(p):
        row, ui = cost[i], u[i]
        for j in range(q):
            reduced = row[j] - ui - v[j]
            if reduced < best and (i, j) not in flow:
                best, entering = reduced, (i, j)
    return entering


def _pivot(
    flow: dict[tuple[int, int], float],
    adjacent: list[list[int]],
    entering: tuple[int, int],
    p: int,
) -> None:
    """Push flow round the cycle that `entering` closes; drop the cell that empties first."""
    i, j = entering
    came_from = {i: i}
    stack = [i]
    while stack and p + j not in came_from:
        node = stack.pop()
        for other in adjacent[node]:
            if other not in came_from:
                came_from[other] = node
                stack.append(other)
    cells: list[tuple[int, int]] = []  # from column j back to row i: -, +, -, ..., -
    node = p + j
    while node != i:
        prev = came_from[node]
        cells.append((prev, node - p) if prev < p else (node, prev - p))
        node = prev
    minus = cells[0::2]
    leaving = min(minus, key=lambda cell: flow[cell])
    theta = flow[leaving]
    for cell in minus:
        flow[cell] -= theta
    for cell in cells[1::2]:
        flow[cell] += theta
    del flow[leaving]
    flow[entering] = theta
    li, lj = leaving
    adjacent[li].remove(p + lj)
    adjacent[p + lj].remove(li)
    adjacent[i].append(p + j)
    adjacent[p + j].append(i)


def highs_cost(
    supply: Sequence[float], demand: Sequence[float], cost: np.ndarray | list[list[float]]
) -> float:
    """Minimal cost of shipping `supply` to `demand` (equal totals) by HiGHS, the
    transportation problem written sparsely: one constraint per row and per column."""
    costs = np.asarray(cost, dtype=float)
    p, q = costs.shape
    cells = np.arange(p * q)
    rows = coo_matrix((np.ones(p * q), (np.repeat(np.arange(p), q), cells)), shape=(p, p * q))
    cols = coo_matrix((np.ones(p * q), (np.tile(np.arange(q), p), cells)), shape=(q, p * q))
    # The last constraint is implied by the others; dropping it keeps HiGHS well-posed.
    a_eq = vstack([rows, cols]).tocsr()[:-1]
    b_eq = np.concatenate([np.asarray(supply, dtype=float), np.asarray(demand, dtype=float)])[:-1]
    result = linprog(costs.ravel(), A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    if result.status != 0:
        raise InvalidInputError(f"the transport problem has no solution: {result.message}")
    return float(result.fun)


def emd_linprog(
    a: Sequence[float], b: Sequence[float], ground: np.ndarray | Sequence[Sequence[float]]
) -> float:
    """EMD by HiGHS on the full (unreduced) problem: an independent check of `emd`."""
    g = GroundDistance(ground)
    a_list, b_list = g._check(a, b)
    total = sum(a_list)
    if total <= 0.0:
        return 0.0
    scale = sum(b_list) / total  # remove round-off so that the constraints are consistent
    return highs_cost(a_list, [v / scale for v in b_list], g.matrix.tolist()) / total
