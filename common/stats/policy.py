"""The decision settings of a campaign: one frozen value, validated once.

Defaults are the paper's: prior Beta(2, 2), 95% HDI, ROPE [-0.015, 0.015], blocks of
10 games per formation between comparisons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cornerfarm.common.errors import InvalidInputError

RULES = ("paper", "glr")
"""paper: HDI of the difference against the ROPE; glr: GLR (Chernoff) stopping at 1 - delta."""
ALLOCATIONS = ("blocks", "top-two")
"""blocks: M games per active formation per round (the paper); top-two: Top-Two Thompson."""
GOALS = ("best", "ranking")
"""best: stop once the best formation is certain; ranking: stop once every pair is decided."""
CHECK_ORDERS = ("rope-first", "sign-first")
"""paper rule: whether "HDI inside the ROPE" (equal) is checked before "HDI excludes 0"
(rope-first, Kruschke's order) or after (sign-first). See common/stats/compare.py."""

DEFAULT_PRIOR = (2.0, 2.0)
DEFAULT_MASS = 0.95
DEFAULT_ROPE = (-0.015, 0.015)
DEFAULT_DELTA = 0.05
DEFAULT_BLOCK_GAMES = 10
DEFAULT_MAX_GAMES = 3000
"""Per-cluster budget in games; at the budget the ranking by posterior mean is reported."""
DEFAULT_TOP_TWO_BETA = 0.5
"""Top-Two: probability of playing the posterior leader (Russo 2016)."""


@dataclass(frozen=True)
class DecisionPolicy:
    """How a cluster's formations are compared, allocated games, and retired."""

    prior: tuple[float, float] = DEFAULT_PRIOR
    mass: float = DEFAULT_MASS
    rope: tuple[float, float] = DEFAULT_ROPE
    rule: str = "paper"
    hdi_shortcut: bool = False
    """paper rule only: take the difference from the two HDIs (the paper's shortcut)
    instead of the exact distribution of p1 - p2."""
    delta: float = DEFAULT_DELTA
    allocation: str = "blocks"
    block_games: int = DEFAULT_BLOCK_GAMES
    goal: str = "best"
    max_games: int = DEFAULT_MAX_GAMES
    top_two_beta: float = DEFAULT_TOP_TWO_BETA
    check_order: str = "rope-first"
    """paper rule: which of "equal" (HDI inside the ROPE) and "greater"/"less" (HDI on one
    side of 0) is checked first when both hold."""

    def __post_init__(self) -> None:
        a, b = self.prior
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise InvalidInputError(
                f"prior must be two positive numbers (a, b), got {self.prior!r}"
            )
        if not 0.0 < self.mass < 1.0:
            raise InvalidInputError(f"mass must be strictly between 0 and 1, got {self.mass!r}")
        lo, hi = self.rope
        if not lo < hi:
            raise InvalidInputError(
                f"rope must be a non-empty interval [low, high] with low < high, got {self.rope!r}"
            )
        if self.rule == "paper" and min(a, b) < 1.0:
            raise InvalidInputError(
                "the paper rule needs a prior with a, b >= 1, so that every difference of "
                f"posteriors has a single HDI interval; got {self.prior!r}"
            )
        if self.check_order not in CHECK_ORDERS:
            raise InvalidInputError(
                f"check_order must be one of {', '.join(CHECK_ORDERS)}, got {self.check_order!r}"
            )
        if self.rule not in RULES:
            raise InvalidInputError(f"rule must be one of {', '.join(RULES)}, got {self.rule!r}")
        if self.allocation not in ALLOCATIONS:
            raise InvalidInputError(
                f"allocation must be one of {', '.join(ALLOCATIONS)}, got {self.allocation!r}"
            )
        if self.goal not in GOALS:
            raise InvalidInputError(f"goal must be one of {', '.join(GOALS)}, got {self.goal!r}")
        if not 0.0 < self.delta < 1.0:
            raise InvalidInputError(f"delta must be strictly between 0 and 1, got {self.delta!r}")
        if self.block_games < 1:
            raise InvalidInputError(f"block_games must be at least 1, got {self.block_games!r}")
        if self.max_games < 1:
            raise InvalidInputError(f"max_games must be at least 1, got {self.max_games!r}")
        if not 0.0 < self.top_two_beta < 1.0:
            raise InvalidInputError(
                f"top_two_beta must be strictly between 0 and 1, got {self.top_two_beta!r}"
            )
