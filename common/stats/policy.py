"""The decision settings of a campaign: one frozen value, validated once.

Defaults are the paper's: prior Beta(2, 2), 95% HDI, ROPE [-0.015, 0.015], blocks of
10 games per formation between comparisons.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from enum import StrEnum
from typing import TypeVar

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.bounds import check_at_least_one, check_open_unit


class Rule(StrEnum):
    """How a pair of formations is compared."""

    PAPER = "paper"
    """HDI of the difference against the ROPE (the paper's Section 5.3)."""
    GLR = "glr"
    """GLR (Chernoff) stopping at 1 - delta."""
    ODDS = "odds"
    """Games paired by issue order, the odds ratio's conditional likelihood mixed over a
    grid, stopping at 1 - delta with a proof (`odds.odds_threshold`)."""


class Unit(StrEnum):
    """What the proven rules count as one draw of evidence."""

    KICK = "kick"
    """A corner kick: the odds rule's conditional likelihood of each game pair's kicks,
    GLR's kick counts. Their proofs need the kicks independent: true of the synthetic
    backend's games, not of real ones (the kicks of a game share its players)."""
    GAME = "game"
    """A game: the odds rule's bet on each game pair (`game_odds.py`), whose proof holds
    whatever the kicks of a game share. GLR has no game form."""


class Threshold(StrEnum):
    """rule glr: how much evidence Z decides a pair (see `compare`)."""

    PROVEN = "proven"
    """log(U / delta) + c(n1, k1) + c(n2, k2), c(n, k) <= log(n + 1), U = `wrong_pairs`:
    a decided cluster's answer (goal best: its best formation; goal ranking: every
    decision) is right with probability at least 1 - delta, whatever the allocation and
    whenever the comparisons are looked at (`compare.glr_threshold_proven` gives the
    proof; at the budget there is no such guarantee)."""
    HEURISTIC = "heuristic"
    """log((1 + log t) / delta): Garivier & Kaufmann's (2016) recommendation from their
    experiments. A heuristic: it has no proof, and no term for the number of formations."""


class TieBreak(StrEnum):
    """At "equal" (the paper rule's ROPE), which formation of the pair counts as better."""

    VARIANCE = "variance"
    """The smaller posterior variance (the paper's), then the higher mean."""
    MEAN = "mean"
    """The higher posterior mean, then the smaller variance."""


class Allocation(StrEnum):
    """Which formations play the next games."""

    BLOCKS = "blocks"
    """M games per active formation per round (the paper)."""
    TOP_TWO = "top-two"
    """Top-Two Thompson sampling."""
    BALANCED = "balanced"
    """The next game to the active formation with the fewest games (then by name);
    decisions after every folded game. Equal games, which the odds rule pairs."""

    @property
    def by_round(self) -> bool:
        """Whether formations are compared only when a whole round has come back."""
        return self == Allocation.BLOCKS


class Goal(StrEnum):
    """When a cluster is finished."""

    BEST = "best"
    """Once the best formation is certain."""
    RANKING = "ranking"
    """Once every pair is decided."""


class CheckOrder(StrEnum):
    """paper rule: whether "HDI inside the ROPE" (equal) is checked before "HDI excludes 0"
    (rope-first, Kruschke's order) or after (sign-first). See common/stats/compare.py."""

    ROPE_FIRST = "rope-first"
    SIGN_FIRST = "sign-first"


E = TypeVar("E", bound=StrEnum)

RULES = tuple(Rule)
ALLOCATIONS = tuple(Allocation)
GOALS = tuple(Goal)
CHECK_ORDERS = tuple(CheckOrder)
THRESHOLDS = tuple(Threshold)
UNITS = tuple(Unit)
TIE_BREAKS = tuple(TieBreak)

DEFAULT_PRIOR = (2.0, 2.0)
"""The paper's prior, Beta(2, 2), for every formation."""
DEFAULT_MASS = 0.95
"""The paper's HDI mass."""
DEFAULT_ROPE = (-0.015, 0.015)
DEFAULT_DELTA = 0.05
DEFAULT_BLOCK_GAMES = 10
DEFAULT_MAX_GAMES = 3000
"""Per-cluster budget in games; at the budget the ranking by posterior mean is reported."""
DEFAULT_TOP_TWO_BETA = 0.5
"""Top-Two: probability of playing the posterior leader (Russo 2016)."""


def wrong_pairs(formations: int, goal: Goal) -> int:
    """U: how many one-sided tests can make a cluster's answer wrong (the union bound).

    Both proven rules (`odds.odds_threshold`, `compare.glr_threshold_proven`) decide each
    pair at delta / U. goal ranking: a wrong order needs a test firing on a pair of
    different rates, K(K - 1) / 2 pairs. goal best: fix one best formation b (by the true
    rates). A decided cluster names a wrong formation only if b was retired, which needs
    a test "j better than b" to fire for some other j; mu_j <= mu_b, so each of these
    K - 1 tests is one whose null holds, and fires with probability at most delta / U.
    Decisions between two other formations are then not covered jointly.
    """
    if formations < 2:
        raise InvalidInputError(f"a comparison needs at least 2 formations, got {formations}")
    if goal == Goal.RANKING:
        return formations * (formations - 1) // 2
    return formations - 1


def choice(kind: type[E], name: str, value: object) -> E:
    """`value` as a member of `kind`, or an error naming the setting and the choices."""
    try:
        return kind(value)
    except ValueError:
        known = ", ".join(m.value for m in kind)
        raise InvalidInputError(f"{name} must be one of {known}, got {value!r}") from None


def check_rope(rope: tuple[float, float]) -> None:
    """A ROPE is a non-empty interval of finite numbers."""
    lo, hi = rope
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidInputError(
            f"rope must be a non-empty interval [low, high] with low < high, got {rope!r}"
        )


@dataclass(frozen=True)
class DecisionPolicy:
    """How a cluster's formations are compared, allocated games, and retired."""

    prior: tuple[float, float] = DEFAULT_PRIOR
    mass: float = DEFAULT_MASS
    rope: tuple[float, float] = DEFAULT_ROPE
    rule: Rule = Rule.PAPER
    hdi_shortcut: bool = False
    """paper rule only: take the difference from the two HDIs (the paper's shortcut)
    instead of the exact distribution of p1 - p2."""
    delta: float = DEFAULT_DELTA
    allocation: Allocation = Allocation.BLOCKS
    block_games: int = DEFAULT_BLOCK_GAMES
    goal: Goal = Goal.BEST
    max_games: int = DEFAULT_MAX_GAMES
    top_two_beta: float = DEFAULT_TOP_TWO_BETA
    check_order: CheckOrder = CheckOrder.ROPE_FIRST
    """paper rule: which of "equal" (HDI inside the ROPE) and "greater"/"less" (HDI on one
    side of 0) is checked first when both hold."""
    threshold: Threshold = Threshold.PROVEN
    """rule glr: the proven threshold, or the heuristic one."""
    tie_break: TieBreak = TieBreak.VARIANCE
    """At "equal": which of the pair counts as better (at the budget, the ranking is by
    posterior mean whichever is chosen, smaller variance breaking ties)."""
    unit: Unit = Unit.KICK
    """The odds rule's unit of evidence: kicks, or games (see `Unit`)."""

    def _check_types(self) -> None:
        """Settings read from a file can be of any type: a count that is not a whole number,
        or a switch that is not true or false, is named before any comparison fails."""
        for name in ("block_games", "max_games"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise InvalidInputError(f"{name} must be a whole number, got {value!r}")
        for name in ("mass", "delta", "top_two_beta"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise InvalidInputError(f"{name} must be a number, got {value!r}")
        if not isinstance(self.hdi_shortcut, bool):
            raise InvalidInputError(
                f"hdi_shortcut must be true or false, got {self.hdi_shortcut!r}"
            )

    def __post_init__(self) -> None:
        # Settings read from a file arrive as strings: keep them as their enums.
        for name, kind in (
            ("rule", Rule),
            ("allocation", Allocation),
            ("goal", Goal),
            ("check_order", CheckOrder),
            ("threshold", Threshold),
            ("tie_break", TieBreak),
            ("unit", Unit),
        ):
            object.__setattr__(self, name, choice(kind, name, getattr(self, name)))
        self._check_types()
        a, b = self.prior
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise InvalidInputError(
                f"prior must be two positive numbers (a, b), got {self.prior!r}"
            )
        check_open_unit("mass", self.mass)
        check_rope(self.rope)
        if self.rule == Rule.PAPER and min(a, b) < 1.0:
            raise InvalidInputError(
                "the paper rule needs a prior with a, b >= 1, so that every difference of "
                f"posteriors has a single HDI interval; got {self.prior!r}"
            )
        if self.rule == Rule.PAPER and not (float(a).is_integer() and float(b).is_integer()):
            # Whole-number parameters keep every posterior's density a polynomial near 0
            # and 1, which the difference HDI's quadrature integrates to 1e-10; with
            # a = 1.5 its mass is off by 2e-4 and a verdict can flip.
            raise InvalidInputError(
                "the paper rule needs a prior of whole numbers (e.g. [2, 2], the paper's), "
                f"for which its difference HDI is exact to 1e-10; got {self.prior!r}"
            )
        if self.unit == Unit.GAME and self.rule != Rule.ODDS:
            raise InvalidInputError(
                "unit game is the odds rule's (its bet on each game pair); "
                + (
                    "GLR counts corner kicks and its proof needs them independent: use rule "
                    "odds for games as the unit, or unit kick"
                    if self.rule == Rule.GLR
                    else "the paper rule's posteriors count corner kicks: leave unit out"
                )
            )
        check_open_unit("delta", self.delta)
        check_at_least_one("block_games", self.block_games)
        check_at_least_one("max_games", self.max_games)
        check_open_unit("top_two_beta", self.top_two_beta)
