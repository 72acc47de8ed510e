"""Comparing two formations: the paper's HDI rule and GLR (Chernoff) stopping.

Every comparison is about formation 1 against formation 2 and ends in one of four
verdicts: GREATER (1 is better), LESS (2 is better), EQUAL (equal for practical purposes)
or UNDECIDED (play more games). The functions come in two forms: one pair at a time,
returning a `Comparison` with a human-readable detail, and vectorised over many pairs
(`*_codes`), returning integer codes, for simulations.

The paper's rule (Section 4.3), on the HDI [u, v] of p1 - p2 and the ROPE [w, z]:
check order "rope-first" (the default, Kruschke's):
    1. w <= u and v <= z   -> EQUAL
    2. u >= 0              -> GREATER
    3. v <= 0              -> LESS
    4. otherwise           -> UNDECIDED
check order "sign-first" tries 2 and 3 before 1. They differ only on an HDI that lies
inside the ROPE and on one side of zero, such as [0.002, 0.013].

The paper takes the difference "from the HDIs instead of the posteriors": with
`shortcut=True` the interval is [l1 - u2, u1 - l2] from the two posterior HDIs; by
default it is the exact HDI of the difference of the two Beta posteriors.

GLR (Garivier & Kaufmann 2016): with empirical rates p1, p2 on n1, n2 corner kicks and
pooled rate m, Z = n1 d(p1, m) + n2 d(p2, m) (d the Bernoulli KL divergence) measures the
evidence that the better-looking formation is better; the pair is decided once
Z > beta(t, delta) = log((1 + log t) / delta), t the corner kicks played in the cluster.
The threshold grows with t, so the test may be looked at after every game.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.beta import BetaPosterior, beta_hdi_many
from cornerfarm.common.stats.difference import diff_hdi_many, normal_diff_hdi
from cornerfarm.common.stats.policy import (
    CheckOrder,
    DecisionPolicy,
    Rule,
    check_rope,
    choice,
)


class Verdict(StrEnum):
    """What a comparison says of formation 1 against formation 2."""

    GREATER = "greater"
    LESS = "less"
    EQUAL = "equal"
    """Equal for practical purposes (the paper rule's ROPE)."""
    UNDECIDED = "undecided"


UNDECIDED, GREATER, LESS, EQUAL = 0, 1, -1, 2
"""Verdict codes of the vectorised functions."""
VERDICT_NAMES = {
    UNDECIDED: Verdict.UNDECIDED,
    GREATER: Verdict.GREATER,
    LESS: Verdict.LESS,
    EQUAL: Verdict.EQUAL,
}

Codes = NDArray[np.int8]


@dataclass(frozen=True)
class Comparison:
    """The verdict on formation 1 against formation 2, and why."""

    verdict: Verdict
    """About formation 1."""
    detail: str
    interval: tuple[float, float] | None = None
    """paper rule: the interval of p1 - p2 that was judged."""
    statistic: float | None = None
    """glr rule: Z, signed (positive when formation 1 looks better)."""
    threshold: float | None = None


# --------------------------------------------------------------------------- paper rule


def interval_codes(
    lo: ArrayLike, hi: ArrayLike, rope: tuple[float, float], order: str = "rope-first"
) -> Codes:
    """The paper's verdict on intervals [lo, hi] of p1 - p2, in the documented order."""
    check_rope(rope)
    order = choice(CheckOrder, "check order", order)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    equal = (lo >= rope[0]) & (hi <= rope[1])
    sign = np.where(lo >= 0.0, GREATER, np.where(hi <= 0.0, LESS, UNDECIDED))
    if order == "rope-first":
        return np.where(equal, EQUAL, sign).astype(np.int8)
    return np.where(sign != UNDECIDED, sign, np.where(equal, EQUAL, UNDECIDED)).astype(np.int8)


def difference_interval(
    a1: ArrayLike,
    b1: ArrayLike,
    a2: ArrayLike,
    b2: ArrayLike,
    mass: float,
    shortcut: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The interval of p1 - p2 the paper's rule judges: exact HDI, or the HDI shortcut."""
    if shortcut:
        l1, u1 = beta_hdi_many(a1, b1, mass)
        l2, u2 = beta_hdi_many(a2, b2, mass)
        return l1 - u2, u1 - l2
    return diff_hdi_many(a1, b1, a2, b2, mass)


def paper_codes(
    a1: ArrayLike,
    b1: ArrayLike,
    a2: ArrayLike,
    b2: ArrayLike,
    mass: float,
    rope: tuple[float, float],
    order: str = "rope-first",
    shortcut: bool = False,
    exact: bool = False,
) -> Codes:
    """The paper's verdicts for many pairs of Beta posteriors.

    `exact`: from the exact HDI of every difference. Otherwise fast: the exact HDI is
    computed only where the normal approximation's endpoints lie within their error
    bound of a threshold (0 or a ROPE end); everywhere else no value inside the bound
    can change the verdict, so the approximation's verdict stands (the bound is measured,
    see `normal_diff_hdi`).
    """
    check_rope(rope)
    if shortcut or exact:
        lo, hi = difference_interval(a1, b1, a2, b2, mass, shortcut=shortcut)
        return interval_codes(lo, hi, rope, order)
    lo, hi, bound = normal_diff_hdi(a1, b1, a2, b2, mass)
    thresholds = np.array([rope[0], 0.0, rope[1]])
    near = np.zeros(lo.shape, dtype=bool)
    for end in (lo, hi):
        near |= np.any(np.abs(end[:, None] - thresholds) <= bound[:, None], axis=1)
    if np.any(near):
        p = [np.broadcast_to(np.asarray(x, dtype=float), lo.shape)[near] for x in (a1, b1, a2, b2)]
        lo[near], hi[near] = diff_hdi_many(*p, mass)
    return interval_codes(lo, hi, rope, order)


def compare_paper(
    first: BetaPosterior,
    second: BetaPosterior,
    mass: float,
    rope: tuple[float, float],
    order: str = "rope-first",
    shortcut: bool = False,
) -> Comparison:
    """The paper's verdict on one pair, with the interval it judged (exact)."""
    lo, hi = difference_interval(first.a, first.b, second.a, second.b, mass, shortcut)
    code = int(interval_codes(lo, hi, rope, order)[0])
    what = "HDI shortcut of difference" if shortcut else "HDI of difference"
    interval = (float(lo[0]), float(hi[0]))
    detail = f"{what} [{interval[0]:.4f}, {interval[1]:.4f}]"
    if code == EQUAL:
        detail += f" inside ROPE [{rope[0]}, {rope[1]}]"
    return Comparison(VERDICT_NAMES[code], detail, interval=interval)


# --------------------------------------------------------------------------- GLR


def bernoulli_kl(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """KL divergence d(p, q) between Bernoulli(p) and Bernoulli(q), elementwise."""
    p = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    q = np.clip(np.asarray(q, dtype=float), 1e-15, 1.0 - 1e-15)
    with np.errstate(divide="ignore", invalid="ignore"):
        left = np.where(p > 0.0, p * np.log(p / q), 0.0)
        right = np.where(p < 1.0, (1.0 - p) * np.log((1.0 - p) / (1.0 - q)), 0.0)
    return left + right


def glr_statistic(n1: ArrayLike, k1: ArrayLike, n2: ArrayLike, k2: ArrayLike) -> NDArray:
    """Signed GLR statistic: > 0 when formation 1 has the higher empirical rate."""
    n1, k1, n2, k2 = (np.asarray(x, dtype=float) for x in (n1, k1, n2, k2))
    with np.errstate(divide="ignore", invalid="ignore"):
        p1 = np.where(n1 > 0, k1 / n1, 0.0)
        p2 = np.where(n2 > 0, k2 / n2, 0.0)
        pooled = np.where(n1 + n2 > 0, (k1 + k2) / (n1 + n2), 0.0)
    z = n1 * bernoulli_kl(p1, pooled) + n2 * bernoulli_kl(p2, pooled)
    z = np.where((n1 > 0) & (n2 > 0), z, 0.0)
    return np.sign(p1 - p2) * z


def glr_threshold(t: ArrayLike, delta: float) -> NDArray[np.float64]:
    """beta(t, delta) = log((1 + log t) / delta), t >= 1 corner kicks played."""
    if not 0.0 < delta < 1.0:
        raise InvalidInputError(f"delta must be strictly between 0 and 1, got {delta!r}")
    t = np.maximum(np.asarray(t, dtype=float), 1.0)
    return np.log((1.0 + np.log(t)) / delta)


def glr_codes(
    n1: ArrayLike, k1: ArrayLike, n2: ArrayLike, k2: ArrayLike, t: ArrayLike, delta: float
) -> Codes:
    """GLR verdicts for many pairs (never EQUAL: the test is one of order)."""
    z = glr_statistic(n1, k1, n2, k2)
    beta = glr_threshold(t, delta)
    return np.where(z > beta, GREATER, np.where(-z > beta, LESS, UNDECIDED)).astype(np.int8)


def compare_glr(first: BetaPosterior, second: BetaPosterior, t: int, delta: float) -> Comparison:
    """The GLR verdict on one pair, `t` the corner kicks played in the cluster so far."""
    z = float(glr_statistic(first.n, first.k, second.n, second.k))
    beta = float(glr_threshold(t, delta))
    code = GREATER if z > beta else LESS if -z > beta else UNDECIDED
    relation = ">" if abs(z) > beta else "<="
    detail = f"GLR {abs(z):.2f} {relation} {beta:.2f}"
    return Comparison(VERDICT_NAMES[code], detail, statistic=z, threshold=beta)


# --------------------------------------------------------------------------- either rule


def verdict_codes(
    policy: DecisionPolicy,
    n1: ArrayLike,
    k1: ArrayLike,
    n2: ArrayLike,
    k2: ArrayLike,
    t: ArrayLike,
    exact: bool = False,
) -> Codes:
    """The policy's rule on many pairs of counts; `t` the corner kicks of each cluster.

    The one place where a rule is chosen: the planner, `validate` and the benchmarks all
    judge through here. `exact` (paper rule): no fast path.
    """
    if policy.rule == Rule.GLR:
        return glr_codes(n1, k1, n2, k2, t, policy.delta)
    pa, pb = policy.prior
    n1, k1, n2, k2 = (np.asarray(x) for x in (n1, k1, n2, k2))
    return paper_codes(
        pa + k1,
        pb + n1 - k1,
        pa + k2,
        pb + n2 - k2,
        policy.mass,
        policy.rope,
        policy.check_order,
        policy.hdi_shortcut,
        exact,
    )


def compare(
    policy: DecisionPolicy, first: BetaPosterior, second: BetaPosterior, t: int
) -> Comparison:
    """The policy's rule on one pair, with the detail a person reads (exact)."""
    if policy.rule == Rule.GLR:
        return compare_glr(first, second, t, policy.delta)
    return compare_paper(
        first, second, policy.mass, policy.rope, policy.check_order, policy.hdi_shortcut
    )


def first_wins_tie(a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike) -> NDArray:
    """At EQUAL, whether formation 1 counts as the better of the pair (the paper's rule).

    The smaller posterior variance wins; at equal variances the higher posterior mean,
    then formation 1 (the first by name).
    """
    a1, b1, a2, b2 = (np.asarray(x, dtype=float) for x in (a1, b1, a2, b2))
    s1, s2 = a1 + b1, a2 + b2
    var1 = a1 * b1 / (s1 * s1 * (s1 + 1.0))
    var2 = a2 * b2 / (s2 * s2 * (s2 + 1.0))
    return np.where(var1 != var2, var1 < var2, a1 / s1 >= a2 / s2)
