"""The Learner's planner: from a cluster's counts, what to play next and when to stop.

`plan_cluster` is pure: counts, games in flight, the decisions taken so far and the
policy in; a frozen `ClusterPlan` out. Randomness (Top-Two) comes only from `rng`.
Decisions are sticky: the coordinator stores `ClusterPlan.decided` and passes it back,
so a pair once decided stays decided and a restart from the database plans the same.

Goals. best: a decided pair retires its worse formation; the cluster is finished when
one formation is left. ranking: a pair is settled once decided or implied by decided
pairs (A > B > C settles A > C); the cluster is finished when every pair is settled.
At "equal" the formation with the smaller posterior variance counts as better.

Rankings put a formation after every formation decided better than it (directly or
through others), then order by posterior mean, smaller variance breaking ties, then name.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.allocation import blocks_schedule, top_two_draws
from cornerfarm.common.stats.beta import BetaPosterior, beta_hdi
from cornerfarm.common.stats.compare import Comparison, compare_glr, compare_paper
from cornerfarm.common.stats.policy import DecisionPolicy


@dataclass(frozen=True)
class ArmCounts:
    """What has been folded for one formation in one cluster."""

    games: int
    n: int
    """Corner kicks."""
    k: int
    """Successes."""


@dataclass(frozen=True)
class PairVerdict:
    """A decided pair (only decided pairs are PairVerdicts)."""

    better: str
    """At "equal": the formation with the smaller posterior variance."""
    worse: str
    verdict: str
    """"greater" | "equal"."""
    detail: str
    """e.g. "HDI of difference [0.012, 0.071]" or "GLR 4.10 > 3.20"."""


@dataclass(frozen=True)
class FormationStatus:
    formation: str
    status: str
    """"active" | "retired" | "best"."""
    games: int
    n: int
    k: int
    mean: float
    """Posterior mean."""
    alpha: float
    beta: float
    """The posterior is Beta(alpha, beta)."""
    mass: float

    @functools.cached_property
    def hdi(self) -> tuple[float, float]:
        """The exact `mass` HDI, solved only when someone reads it (the planner does not)."""
        return beta_hdi(self.alpha, self.beta, self.mass)


@dataclass(frozen=True)
class Association:
    """The formation a finished cluster is associated with (the paper's Table 1 row)."""

    cluster: str
    formation: str
    mean: float
    hdi: tuple[float, float]
    ratio: float | None
    """Best posterior mean / second best (None with one formation)."""
    games: int
    """Games the cluster spent in all."""
    reason: str
    """"decided" | "budget reached"."""
    ranking: tuple[str, ...]


@dataclass(frozen=True)
class ClusterPlan:
    cluster: str
    formations: tuple[FormationStatus, ...]
    decided: tuple[PairVerdict, ...]
    """All decided pairs, old and new."""
    schedule: tuple[str, ...]
    """Formations to start ONE game each for now (may repeat)."""
    finished: bool
    association: Association | None
    """Set iff finished."""


def plan_cluster(
    cluster: str,
    arms: Mapping[str, ArmCounts],
    in_flight: Mapping[str, int],
    decided: Sequence[PairVerdict],
    policy: DecisionPolicy,
    rng: np.random.Generator,
    capacity: int,
) -> ClusterPlan:
    """Decide what can be decided, then schedule the next games or finish the cluster."""
    _validate(arms, in_flight, decided, capacity)
    names = sorted(arms)
    posts = {f: BetaPosterior(*policy.prior, n=arms[f].n, k=arms[f].k) for f in names}
    verdicts = list(decided)
    folded = sum(arms[f].games for f in names)
    flying = sum(in_flight.values())
    remaining = max(policy.max_games - folded - flying, 0)

    may_decide = policy.allocation == "top-two" or flying == 0
    if may_decide and len(names) > 1:
        verdicts += _new_verdicts(names, posts, verdicts, policy)
    active = _active(names, verdicts, policy.goal)

    reason: str | None = None
    if len(names) == 1 or len(active) == 0 or (policy.goal == "best" and len(active) == 1):
        reason = "decided"
    elif flying == 0 and remaining == 0:
        reason = "budget reached"

    schedule: tuple[str, ...] = ()
    if reason is None and may_decide:
        if policy.allocation == "blocks":
            schedule = blocks_schedule(active, policy.block_games)[:remaining]
        else:
            count = min(capacity, remaining)
            a = [posts[f].a for f in active]
            b = [posts[f].b for f in active]
            picks = top_two_draws(a, b, [True] * len(active), policy.top_two_beta, rng, count)
            schedule = tuple(active[i] for i in picks)

    ranking = _ranking(names, posts, verdicts)
    association = None
    if reason is not None:
        association = _association(cluster, ranking, posts, policy.mass, folded, reason)
    statuses = tuple(
        FormationStatus(
            formation=f,
            status=_status(f, active, association),
            games=arms[f].games,
            n=arms[f].n,
            k=arms[f].k,
            mean=posts[f].mean,
            alpha=posts[f].a,
            beta=posts[f].b,
            mass=policy.mass,
        )
        for f in names
    )
    finished = reason is not None
    return ClusterPlan(cluster, statuses, tuple(verdicts), schedule, finished, association)


# --------------------------------------------------------------------------- decisions


def _new_verdicts(
    names: list[str],
    posts: Mapping[str, BetaPosterior],
    old: Sequence[PairVerdict],
    policy: DecisionPolicy,
) -> list[PairVerdict]:
    """Compare every open pair once, in name order, keeping the decisions consistent."""
    new: list[PairVerdict] = []
    kicks = sum(p.n for p in posts.values())
    for first, second in itertools.combinations(names, 2):
        current = [*old, *new]
        if _settled(first, second, current, policy.goal, names):
            continue
        result = _compare(posts[first], posts[second], kicks, policy)
        verdict = _as_pair(first, second, posts, result)
        if verdict is not None:
            new.append(verdict)
    return new


def _compare(
    first: BetaPosterior, second: BetaPosterior, kicks: int, policy: DecisionPolicy
) -> Comparison:
    if policy.rule == "glr":
        return compare_glr(first, second, kicks, policy.delta)
    return compare_paper(
        first, second, policy.mass, policy.rope, policy.check_order, policy.hdi_shortcut
    )


def _as_pair(
    first: str, second: str, posts: Mapping[str, BetaPosterior], result: Comparison
) -> PairVerdict | None:
    if result.verdict == "greater":
        return PairVerdict(first, second, "greater", result.detail)
    if result.verdict == "less":
        return PairVerdict(second, first, "greater", result.detail)
    if result.verdict == "equal":
        key = {f: (posts[f].variance, -posts[f].mean, f) for f in (first, second)}
        better, worse = sorted((first, second), key=key.__getitem__)
        return PairVerdict(better, worse, "equal", result.detail)
    return None


def _settled(a: str, b: str, verdicts: Sequence[PairVerdict], goal: str, names: list[str]) -> bool:
    """Whether the pair needs no more comparing under the goal."""
    if goal == "best":
        retired = {v.worse for v in verdicts}
        return a in retired or b in retired
    above = _dominators(names, verdicts)
    return a in above[b] or b in above[a]


def _dominators(names: Sequence[str], verdicts: Sequence[PairVerdict]) -> dict[str, set[str]]:
    """For each formation, every formation decided better than it, directly or transitively."""
    above: dict[str, set[str]] = {f: set() for f in names}
    for v in verdicts:
        above[v.worse].add(v.better)
    changed = True
    while changed:
        changed = False
        for f in names:
            extra = set().union(*(above[g] for g in above[f])) - above[f] - {f}
            if extra:
                above[f] |= extra
                changed = True
    return above


def _active(names: list[str], verdicts: Sequence[PairVerdict], goal: str) -> list[str]:
    if goal == "best":
        retired = {v.worse for v in verdicts}
        return [f for f in names if f not in retired]
    above = _dominators(names, verdicts)
    return [
        f for f in names if any(g not in above[f] and f not in above[g] for g in names if g != f)
    ]


# --------------------------------------------------------------------------- results


def _ranking(
    names: list[str], posts: Mapping[str, BetaPosterior], verdicts: Sequence[PairVerdict]
) -> tuple[str, ...]:
    above = _dominators(names, verdicts)
    key = {f: (len(above[f]), -posts[f].mean, posts[f].variance, f) for f in names}
    return tuple(sorted(names, key=key.__getitem__))


def _association(
    cluster: str,
    ranking: tuple[str, ...],
    posts: Mapping[str, BetaPosterior],
    mass: float,
    games: int,
    reason: str,
) -> Association:
    best = posts[ranking[0]]
    ratio = best.mean / posts[ranking[1]].mean if len(ranking) > 1 else None
    return Association(
        cluster=cluster,
        formation=ranking[0],
        mean=best.mean,
        hdi=best.hdi(mass),
        ratio=ratio,
        games=games,
        reason=reason,
        ranking=ranking,
    )


def _status(formation: str, active: list[str], association: Association | None) -> str:
    if association is not None and association.formation == formation:
        return "best"
    return "active" if formation in active else "retired"


# --------------------------------------------------------------------------- input


def _validate(
    arms: Mapping[str, ArmCounts],
    in_flight: Mapping[str, int],
    decided: Sequence[PairVerdict],
    capacity: int,
) -> None:
    if not arms:
        raise InvalidInputError("a cluster needs at least one formation, got none")
    for name, c in arms.items():
        if not all(_is_count(x) for x in (c.games, c.n, c.k)):
            raise InvalidInputError(f"counts of {name!r} must be integers, got {c!r}")
        if c.games < 0 or c.n < 0 or c.k < 0 or c.k > c.n:
            raise InvalidInputError(
                f"counts of {name!r} must satisfy 0 <= k <= n and games >= 0, got {c!r}"
            )
    for name, count in in_flight.items():
        if name not in arms:
            raise InvalidInputError(f"games in flight for unknown formation {name!r}")
        if not _is_count(count) or count < 0:
            raise InvalidInputError(f"games in flight of {name!r} must be >= 0, got {count!r}")
    for v in decided:
        if v.better not in arms or v.worse not in arms or v.better == v.worse:
            raise InvalidInputError(f"decided pair names unknown formations: {v!r}")
        if v.verdict not in ("greater", "equal"):
            raise InvalidInputError(f"a decided pair is 'greater' or 'equal', got {v.verdict!r}")
    if not _is_count(capacity) or capacity < 0:
        raise InvalidInputError(f"capacity must be a non-negative integer, got {capacity!r}")


def _is_count(x: object) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)
