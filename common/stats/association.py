"""What a finished cluster is associated with, and where its formations stand.

Plain values, importable without the numerical stack: the store, the table and the
Selector read them as well as the planner.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cornerfarm.common.stats.beta import BetaPosterior


class FormationState(StrEnum):
    """Where a formation stands in its cluster."""

    ACTIVE = "active"
    """Still playing."""
    RETIRED = "retired"
    """Decided worse than another (goal best) or settled against every other (ranking)."""
    BEST = "best"
    """The formation the finished cluster is associated with."""
    BLOCKED = "blocked"
    """Its games fail against every opponent of the cluster (each pairing flagged)."""


class AssociationReason(StrEnum):
    """Why a cluster was finished."""

    DECIDED = "decided"
    BUDGET = "budget reached"
    BLOCKED = "blocked"
    """No formation can be played against the cluster: the association is the posterior
    leader of what was folded, if anything was."""


@dataclass(frozen=True)
class Association:
    """The formation a finished cluster is associated with (the paper's Table 1 row).

    The planner makes it when a cluster finishes; the store keeps it (sticky), and later
    games only refresh its numbers (`refreshed`).
    """

    cluster: str
    formation: str
    mean: float
    hdi: tuple[float, float]
    ratio: float | None
    """Best posterior mean / second best (None with one formation)."""
    games: int
    """Games the cluster spent in all."""
    reason: AssociationReason
    ranking: tuple[str, ...]

    def refreshed(self, posteriors: Mapping[str, BetaPosterior]) -> Association:
        """The same decision with the numbers of the counts now (late or validation games)."""
        chosen = posteriors[self.formation]
        others = [p.mean for f, p in posteriors.items() if f != self.formation]
        second = max(others) if others else 0.0
        return Association(
            self.cluster,
            self.formation,
            chosen.mean,
            chosen.hdi,
            chosen.mean / second if second > 0 else None,
            sum(p.games for p in posteriors.values()),
            self.reason,
            self.ranking,
        )
