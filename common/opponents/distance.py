"""The distance between two teams' defences: one choice for the Clusterer and the Selector.

`positions` (the default): Wasserstein-1 between the defenders' positions, in metres
per defender (`positions.py`); no partition enters it, so no block edge splits two
defences that differ by a small shift. `blocks` (the paper's): the EMD between block
histograms (`emd.py`), which depends on where the block edges are drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents.clusters_file import (  # noqa: F401 (re-exported)
    DEFAULT_DISTANCE,
    LEGACY_DISTANCE,
    Distance,
)
from cornerfarm.common.opponents.distributions import MASS_TOLERANCE, TeamDistribution
from cornerfarm.common.opponents.emd import GroundDistance, highs_cost
from cornerfarm.common.opponents.partition import Partition
from cornerfarm.common.opponents.positions import Points


class TeamMetric:
    """One distance, prepared for many pairs: `row` per team, then `pair` per pair."""

    def __init__(self, kind: Distance | str, partition: Partition) -> None:
        try:
            self.kind = Distance(kind)
        except ValueError:
            known = ", ".join(d.value for d in Distance)
            raise InvalidInputError(f"distance must be one of {known}, got {kind!r}") from None
        self.partition = partition
        self._ground = GroundDistance(partition.ground_distance())

    def row(self, team: TeamDistribution) -> Any:
        """What `pair` needs of one team; InvalidInputError if the team lacks it."""
        if self.kind is Distance.BLOCKS:
            if len(team.distribution) != self.partition.size:
                raise InvalidInputError(
                    f"team {team.name}: distribution has {len(team.distribution)} entries, "
                    f"the partition has {self.partition.size} blocks"
                )
            return [float(v) for v in team.distribution]
        if not team.positions:
            raise InvalidInputError(
                f"team {team.name}: no defenders' positions stored (a clusters file or "
                "database made with distance 'blocks'); use distance 'blocks' or cluster "
                "its logs again"
            )
        return np.asarray(team.positions, dtype=float)

    def pair(self, a: Any, b: Any) -> float:
        if self.kind is Distance.BLOCKS:
            return self._ground.emd(a, b)
        return w1(a, b)

    def between(self, a: TeamDistribution, b: TeamDistribution) -> float:
        return self.pair(self.row(a), self.row(b))

    def rows(self, teams: Sequence[TeamDistribution]) -> list[Any]:
        rows = [self.row(t) for t in teams]
        if self.kind is Distance.POSITIONS and len({len(r) for r in rows}) > 1:
            sizes = sorted({len(r) for r in rows})
            raise InvalidInputError(
                f"teams' positions are compressed to different sizes {sizes}: cluster "
                "their logs together"
            )
        return rows


def w1(a: Points, b: Points) -> float:
    """W1 between two supports of equal-mass points (metres per defender), exact."""
    if len(a) != len(b):
        raise InvalidInputError(
            f"supports of {len(a)} and {len(b)} points: compress both to the same size"
        )
    cost = cdist(a, b)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def w1_exact(a: Points, wa: NDArray, b: Points, wb: NDArray) -> float:
    """W1 between two weighted point sets of equal total mass, by linear programming.

    Uncompressed and slow (seconds for 400 points a side): for checks and benchmarks."""
    wa = np.asarray(wa, dtype=float)
    wb = np.asarray(wb, dtype=float)
    total = float(wa.sum())
    if abs(total - float(wb.sum())) > MASS_TOLERANCE * max(total, 1.0):
        raise InvalidInputError(f"masses differ: {total} and {float(wb.sum())}")
    cost = cdist(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return highs_cost(wa, wb, cost) / total
