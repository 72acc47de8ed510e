"""The Learner's planner: from a cluster's counts, what to play next and when to stop.

`plan_cluster` is pure: counts, games in flight, the decisions taken so far and the
policy in; a frozen `ClusterPlan` out. Randomness (Top-Two) comes only from `rng`.
Decisions are sticky: the coordinator stores `ClusterPlan.decided` and passes it back,
so a pair once decided stays decided and a restart from the database plans the same.

What is decided after the counts is `judge.decide`, the step that `validate` and the
benchmarks simulate too; the planner adds what a farm needs around it: rounds and games
in flight, the budget, the schedule of the next games, and the association.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats import judge
from cornerfarm.common.stats.allocation import next_games
from cornerfarm.common.stats.association import (
    Association,
    AssociationReason,
    FormationState,
)
from cornerfarm.common.stats.beta import BetaPosterior
from cornerfarm.common.stats.compare import EQUAL, Verdict, compare
from cornerfarm.common.stats.game_odds import GameBets
from cornerfarm.common.stats.odds import PairEvidence, odds_threshold, pair_index
from cornerfarm.common.stats.policy import Allocation, DecisionPolicy, Rule, Unit


@dataclass(frozen=True)
class ArmCounts:
    """What has been folded for one formation in one cluster."""

    games: int
    n: int
    """Corner kicks."""
    k: int
    """Successes."""
    series: tuple[tuple[int, int], ...] = ()
    """The odds rule's input: the (n, k) of each game in the order the games were
    issued, up to the first not yet folded (abandoned games left out)."""
    rounds: tuple[int, int] | None = None
    """GLR's input: (n, k) over the formation's complete rounds (`round_counts`); None:
    its counts, as a single opponent's with nothing in flight makes them."""


def round_counts(series: Sequence[tuple[int, int]], rotation: int) -> tuple[int, int]:
    """(n, k) over a formation's complete rounds: its games in issue order, up to the
    first not yet folded (`series`), cut to a whole number of turns of its `rotation`
    opponents (`allocation.opponent_turn`), so that it has met each of them equally
    often: what GLR's proof with several opponents counts (`compare.glr_threshold_proven`)."""
    if rotation < 1:
        raise InvalidInputError(f"a formation plays at least one opponent, got {rotation}")
    whole = len(series) - len(series) % rotation
    return sum(n for n, _ in series[:whole]), sum(k for _, k in series[:whole])


@dataclass(frozen=True)
class PairVerdict:
    """A decided pair (only decided pairs are PairVerdicts)."""

    better: str
    """At "equal": the one the policy's tie-break names (`compare.first_wins_tie`)."""
    worse: str
    verdict: Verdict
    """GREATER or EQUAL."""
    detail: str
    """e.g. "HDI of difference [0.012, 0.071]" or "GLR 4.10 > 3.20"."""


@dataclass(frozen=True)
class FormationStatus:
    formation: str
    status: FormationState
    posterior: BetaPosterior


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
    spent: int = 0
    """Games played against the budget: folded and failed."""


def plan_cluster(
    cluster: str,
    arms: Mapping[str, ArmCounts],
    in_flight: Mapping[str, int],
    decided: Sequence[PairVerdict],
    policy: DecisionPolicy,
    rng: np.random.Generator,
    capacity: int,
    blocked: Collection[str] = (),
    failed: Mapping[str, int] | None = None,
) -> ClusterPlan:
    """Decide what can be decided, then schedule the next games or finish the cluster.

    `blocked`: formations whose games fail against every opponent of the cluster; the
    cluster decides without them while two or more are left, and is finished as BLOCKED
    when one or none is left (the one, if its games can be played, is named).
    `failed`: games played per formation that failed; they count against the budget.
    """
    _validate(arms, in_flight, decided, capacity)
    names = sorted(arms)
    playable = [f for f in names if f not in blocked]
    folded = sum(arms[f].games for f in names)
    flying = sum(in_flight.values())
    spent = folded + sum((failed or {}).values())
    remaining = max(policy.max_games - spent - flying, 0)

    verdicts = list(decided)
    may_decide = not policy.allocation.by_round or flying == 0
    board, n, k = _board(playable, arms, decided)
    evidence = None
    if policy.rule == Rule.ODDS:
        kind = GameBets if policy.unit == Unit.GAME else PairEvidence
        evidence = kind.of_series([arms[f].series for f in playable])
    if may_decide:
        dn, dk = (n, k) if policy.rule != Rule.GLR else _rounds(playable, arms)
        new = judge.decide(
            board, dn, dk, policy, exact=True, formations=len(names), evidence=evidence
        )
        verdicts += [_pair_verdict(playable, arms, policy, d, evidence, len(names)) for d in new]
    active = [f for f, on in zip(playable, board.active(policy.goal)[0], strict=True) if on]

    # One formation left playable because the others are blocked has beaten nobody: the
    # cluster is not decided but blocked, once the games in flight have settled whether
    # that formation can be played at all.
    lone = bool(blocked) and len(playable) == 1
    reason: AssociationReason | None = None
    if not playable or (lone and flying == 0):
        reason = AssociationReason.BLOCKED
    elif not lone and board.finished(policy.goal)[0]:
        reason = AssociationReason.DECIDED
    elif flying == 0 and remaining == 0:
        reason = AssociationReason.BUDGET

    schedule: tuple[str, ...] = ()
    if reason is None and may_decide and not lone:
        count = min(capacity, remaining)
        if policy.allocation == Allocation.BLOCKS:  # a whole round, whatever the capacity
            count = min(policy.block_games * len(active), remaining)
        picks = next_games(
            policy.allocation,
            [[arms[f].games + in_flight.get(f, 0) for f in active]],
            [[policy.prior[0] + arms[f].k for f in active]],
            [[policy.prior[1] + arms[f].n - arms[f].k for f in active]],
            [[True] * len(active)],
            count,
            policy.top_two_beta,
            rng,
        )[0]
        schedule = tuple(active[i] for i in picks)

    posts = {
        f: BetaPosterior.of(policy.prior, arms[f].games, arms[f].n, arms[f].k, policy.mass)
        for f in names
    }
    ranking = _ranking(names, playable, board, n, k, posts, policy)
    association = None
    if reason is not None:
        association = _association(cluster, ranking, posts, folded, reason)
    statuses = tuple(
        FormationStatus(f, _state(f, active, blocked, association), posts[f]) for f in names
    )
    finished = reason is not None
    return ClusterPlan(cluster, statuses, tuple(verdicts), schedule, finished, association, spent)


def _board(
    names: list[str], arms: Mapping[str, ArmCounts], decided: Sequence[PairVerdict]
) -> tuple[judge.Board, np.ndarray, np.ndarray]:
    """One run of `judge` over `names`: their counts and the decisions among them."""
    column = {f: i for i, f in enumerate(names)}
    n = np.array([[arms[f].n for f in names]], dtype=np.int64)
    k = np.array([[arms[f].k for f in names]], dtype=np.int64)
    board = judge.Board.empty(1, len(names))
    for v in decided:
        if v.better in column and v.worse in column:
            board.better[0, column[v.better], column[v.worse]] = True
            board.equal[0, column[v.better], column[v.worse]] = v.verdict == Verdict.EQUAL
    return board, n, k


def _rounds(names: list[str], arms: Mapping[str, ArmCounts]) -> tuple[np.ndarray, np.ndarray]:
    """GLR's (1, K) counts: each formation's over its complete rounds."""
    counts = [arms[f].rounds or (arms[f].n, arms[f].k) for f in names]
    return (
        np.array([[c[0] for c in counts]], dtype=np.int64),
        np.array([[c[1] for c in counts]], dtype=np.int64),
    )


def _ranking(
    names: list[str],
    playable: list[str],
    board: judge.Board,
    n: np.ndarray,
    k: np.ndarray,
    posts: Mapping[str, BetaPosterior],
    policy: DecisionPolicy,
) -> tuple[str, ...]:
    """The playable formations in the judge's order, then the blocked ones by mean."""
    ranked = [playable[i] for i in judge.ranking(board, n, k, policy)[0]] if playable else []
    rest = sorted((f for f in names if f not in playable), key=lambda f: (-posts[f].mean, f))
    return (*ranked, *rest)


def _pair_verdict(
    names: list[str],
    arms: Mapping[str, ArmCounts],
    policy: DecisionPolicy,
    decision: tuple[int, int, int, int],
    evidence: PairEvidence | None,
    formations: int,
) -> PairVerdict:
    """A decision of `judge.decide` as a PairVerdict, with the detail a person reads."""
    _, better, worse, code = decision
    if evidence is not None:
        pair = pair_index(min(better, worse), max(better, worse), len(names))
        side = 0 if better < worse else 1
        strength = float(evidence.log_evidence(np.array([0]), pair)[0, side])
        games = int(evidence.tables[0, pair])
        beta = odds_threshold(policy.delta, formations, policy.goal)
        detail = f"odds evidence {strength:.2f} >= {beta:.2f} over {games} game pairs"
        return PairVerdict(names[better], names[worse], Verdict.GREATER, detail)
    first, second = sorted((names[better], names[worse]))
    counted = {  # what the decision was taken on: GLR's complete rounds
        f: (arms[f].rounds or (arms[f].n, arms[f].k)) if policy.rule == Rule.GLR
        else (arms[f].n, arms[f].k)
        for f in names
    }  # fmt: skip
    posts = {f: BetaPosterior(*policy.prior, *counted[f]) for f in (first, second)}
    kicks = sum(counted[f][0] for f in names)  # as judge.decide counts them
    detail = compare(policy, posts[first], posts[second], kicks, len(arms)).detail
    verdict = Verdict.EQUAL if code == EQUAL else Verdict.GREATER
    return PairVerdict(names[better], names[worse], verdict, detail)


def _association(
    cluster: str,
    ranking: tuple[str, ...],
    posts: Mapping[str, BetaPosterior],
    games: int,
    reason: AssociationReason,
) -> Association:
    best = posts[ranking[0]]
    ratio = best.mean / posts[ranking[1]].mean if len(ranking) > 1 else None
    return Association(
        cluster=cluster,
        formation=ranking[0],
        mean=best.mean,
        hdi=best.hdi,
        ratio=ratio,
        games=games,
        reason=reason,
        ranking=ranking,
    )


def _state(
    formation: str,
    active: list[str],
    blocked: Collection[str],
    association: Association | None,
) -> FormationState:
    if formation in blocked:
        return FormationState.BLOCKED
    if association is not None and association.formation == formation:
        return FormationState.BEST
    return FormationState.ACTIVE if formation in active else FormationState.RETIRED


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
        if len(c.series) > c.games or not all(
            _is_count(gn) and _is_count(gk) and 0 <= gk <= gn for gn, gk in c.series
        ):
            raise InvalidInputError(
                f"the games of {name!r} must be at most its {c.games} games, each with "
                f"0 <= k <= n, got {c.series!r}"
            )
    for name, count in in_flight.items():
        if name not in arms:
            raise InvalidInputError(f"games in flight for unknown formation {name!r}")
        if not _is_count(count) or count < 0:
            raise InvalidInputError(f"games in flight of {name!r} must be >= 0, got {count!r}")
    for v in decided:
        if v.better not in arms or v.worse not in arms or v.better == v.worse:
            raise InvalidInputError(f"decided pair names unknown formations: {v!r}")
        if v.verdict not in (Verdict.GREATER, Verdict.EQUAL):
            raise InvalidInputError(f"a decided pair is 'greater' or 'equal', got {v.verdict!r}")
    if not _is_count(capacity) or capacity < 0:
        raise InvalidInputError(f"capacity must be a non-negative integer, got {capacity!r}")


def _is_count(x: object) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)
