"""What a finished cluster is associated with, and where its formations stand.

Plain values, importable without the numerical stack: the store, the table and the
Selector read them as well as the planner.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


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

    The planner makes it when a cluster finishes; the store keeps it as it was made:
    its numbers are the ones it was decided on. Games folded after it (late games, the
    per-team validation games) are counted apart (`table`'s `later_games`) and never
    change it.
    """

    cluster: str
    formation: str
    mean: float
    hdi: tuple[float, float]
    ratio: float | None
    """Best posterior mean / second best (None with one formation)."""
    games: int
    """Games the cluster had folded when it was decided."""
    reason: AssociationReason
    ranking: tuple[str, ...]
