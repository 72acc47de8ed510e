"""Comparing two formations: the paper's HDI rule and GLR (Chernoff) stopping.

Every comparison is about formation 1 against formation 2 and ends in one of four
verdicts: GREATER (1 is better), LESS (2 is better), EQUAL (equal for practical purposes)
or UNDECIDED (play more games). The functions come in two forms: one pair at a time,
returning a `Comparison` with a human-readable detail, and vectorised over many pairs
(`*_codes`), returning integer codes, for simulations.

The paper's rule (Section 5.3), on the HDI [u, v] of p1 - p2 and the ROPE [w, z]:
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
evidence that the better-looking formation is better; the pair is decided once Z passes
a threshold, which may be looked at after every game: `glr_threshold_proven` (with its
proof) or `glr_threshold_heuristic` (Garivier & Kaufmann's recommendation from
experiments, with no proof). The odds rule, which judges game pairs, is `odds`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.beta import BetaPosterior, beta_hdi_many, mean_variance
from cornerfarm.common.stats.bounds import check_open_unit
from cornerfarm.common.stats.difference import (
    FAST_PATH_MASSES,
    diff_hdi_many,
    normal_diff_hdi,
)
from cornerfarm.common.stats.odds import odds_codes, odds_threshold
from cornerfarm.common.stats.policy import (
    CheckOrder,
    DecisionPolicy,
    Goal,
    Rule,
    Threshold,
    TieBreak,
    check_rope,
    choice,
    wrong_pairs,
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
    lo: ArrayLike,
    hi: ArrayLike,
    rope: tuple[float, float],
    order: CheckOrder | str = CheckOrder.ROPE_FIRST,
) -> Codes:
    """The paper's verdict on intervals [lo, hi] of p1 - p2, in the documented order."""
    check_rope(rope)
    order = choice(CheckOrder, "check order", order)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    equal = (lo >= rope[0]) & (hi <= rope[1])
    sign = np.where(lo >= 0.0, GREATER, np.where(hi <= 0.0, LESS, UNDECIDED))
    if order is CheckOrder.ROPE_FIRST:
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
    order: CheckOrder | str = CheckOrder.ROPE_FIRST,
    shortcut: bool = False,
    exact: bool = False,
) -> Codes:
    """The paper's verdicts for many pairs of Beta posteriors.

    `exact`: from the exact HDI of every difference. Otherwise fast: the exact HDI is
    computed only where the normal approximation's endpoints lie within their error
    bound of a threshold (0 or a ROPE end); everywhere else no value inside the bound
    can change the verdict, so the approximation's verdict stands (the bound is measured,
    see `normal_diff_hdi`; outside the masses it was checked at, FAST_PATH_MASSES, every
    interval is exact).
    """
    check_rope(rope)
    checked = FAST_PATH_MASSES[0] <= mass <= FAST_PATH_MASSES[1]
    if shortcut or exact or not checked:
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
    order: CheckOrder | str = CheckOrder.ROPE_FIRST,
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


def glr_threshold_heuristic(t: ArrayLike, delta: float) -> NDArray[np.float64]:
    """beta(t, delta) = log((1 + log t) / delta), t >= 1 corner kicks played.

    A heuristic (Garivier & Kaufmann 2016, Section 5, from experiments): not proven."""
    check_open_unit("delta", delta)
    t = np.maximum(np.asarray(t, dtype=float), 1.0)
    return np.log((1.0 + np.log(t)) / delta)


def mixture_cost(n: ArrayLike, k: ArrayLike) -> NDArray[np.float64]:
    """c(n, k) = log(n + 1) + log P(Binomial(n, k/n) = k), at most log(n + 1).

    What the uniform mixture of likelihood ratios falls short of the best single one:
    n d(k/n, mu) = log M_n(mu) + c(n, k) exactly (see `glr_threshold_proven`)."""
    n = np.maximum(np.asarray(n, dtype=float), 0.0)
    k = np.clip(np.asarray(k, dtype=float), 0.0, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(n > 0, k / n, 0.0)
    log_choose = special.gammaln(n + 1) - special.gammaln(k + 1) - special.gammaln(n - k + 1)
    log_pmf = log_choose + special.xlogy(k, p) + special.xlogy(n - k, 1.0 - p)
    return np.log1p(n) + np.minimum(log_pmf, 0.0)


def glr_threshold_proven(
    n1: ArrayLike,
    k1: ArrayLike,
    n2: ArrayLike,
    k2: ArrayLike,
    delta: float,
    formations: int,
    goal: Goal = Goal.RANKING,
) -> NDArray[np.float64]:
    """beta = log(U / delta) + c(n1, k1) + c(n2, k2), U = `policy.wrong_pairs(K, goal)`
    (K(K-1)/2 for goal ranking, K - 1 for goal best), c the `mixture_cost` (at most
    log(n + 1): the threshold is at most log(U / delta) + log(n1 + 1) + log(n2 + 1)).

    Theorem. Let a cluster have K formations and S opponents; let every corner kick of a
    game of formation a against opponent o be an independent Bernoulli(mu_a,o) draw (the
    kicks of one game independent too: `Unit.KICK`); let each formation's games take turns
    among the S opponents in issue order (`allocation.opponent_turn`), each game of the
    campaign's corner kicks, and let Z_ij be computed on each formation's complete rounds
    (`planner.round_counts`: its games in issue order up to the first not yet folded, cut
    to a whole number of turns); let which formation plays each new game depend only on
    results counted before (any allocation, games in flight included). Write
    mu_a = (1 / S) sum_o mu_a,o, a's rate against the cluster with each opponent weighed
    alike. If a pair (i, j) is decided "i better" only when Z_ij > beta, then with
    probability at least 1 - delta: (goal ranking) no decision of the cluster, at any time,
    puts a lower mu above a higher one; (goal best) a formation of the highest mu, fixed in
    advance by the rates, is never retired, so a cluster that ends decided names a
    formation with the highest mu. Under goal best a decision between two other formations
    is wrong with probability at most delta / U each, with no joint guarantee, and at the
    budget the ranking by posterior mean has none (as for the odds rule:
    `odds.odds_threshold` says what the theorems do not say). A pairing flagged during the
    campaign changes its formation's turns: its rounds from then on are over the opponents
    left, which this statement does not cover.

    Proof. (1) For one formation with rates mu_o, after its complete rounds (n kicks, k
    successes), let M(mu) = integral over q in [0, 1] of q^k (1 - q)^(n - k) /
    (mu^k (1 - mu)^(n - k)) dq, mu its average rate. Given everything before a round, one
    game of n0 kicks against each opponent, the round multiplies the integrand by a
    factor whose mean is prod_o (1 + y_o)^n0, y_o = (mu_o - mu)(q - mu) / (mu (1 - mu)),
    sum_o y_o = 0: by the inequality of arithmetic and geometric means it is at most 1.
    So M, read at the ends of the formation's rounds, is a non-negative supermartingale
    starting at 1 (its rounds' games are chosen from results before them), and so is the
    product M^i M^j of two formations' (their kicks are independent given the choices),
    read as rounds complete (issue order: what a round holds does not depend on what it
    scored). (2) The integral is B(k + 1, n - k + 1) = 1 / ((n + 1) C(n, k)), so with
    p = k / n, log M(mu) = n d(p, mu) - c(n, k), c(n, k) = log(n + 1) + log(C(n, k)
    p^k (1-p)^(n-k)) <= log(n + 1) (a binomial probability is at most 1).
    (3) If mu_i <= mu_j, the pair (mu_i, mu_j) is one of the alternatives over which Z_ij
    takes its infimum (Z_ij = inf over l_i <= l_j of N_i d(p_i, l_i) + N_j d(p_j, l_j),
    reached at the pooled rate), so Z_ij <= N_i d(p_i, mu_i) + N_j d(p_j, mu_j) =
    log(M^i M^j) + c_i + c_j. A wrong "i better" therefore needs M^i M^j > U / delta at
    some time; by Ville's inequality (Ville 1939: P(sup_t M_t >= c) <= 1/c for a
    non-negative supermartingale starting at 1) that has probability at most delta / U.
    (4) goal ranking: a union bound over the U = K(K - 1)/2 pairs (either direction of
    a pair is the same event) gives delta. Decisions implied through others (A > B and
    B > C) are right whenever the direct ones are. goal best: fix a best formation b;
    a decided cluster names a wrong formation only if b was retired, which needs "j
    better than b" for some j, with mu_j <= mu_b: U = K - 1 tests, each wrong with
    probability at most delta / U. With one opponent a round is one game and mu_a its
    rate.

    The mixture argument is the method of mixtures of Robbins (1970), as used for
    sequential tests by Kaufmann & Koolen (2021), "Mixture martingales revisited with
    applications to sequential tests and confidence intervals", JMLR 22(246).
    """
    check_open_unit("delta", delta)
    union = wrong_pairs(formations, goal)
    return np.log(union / delta) + mixture_cost(n1, k1) + mixture_cost(n2, k2)


def glr_threshold(
    policy: DecisionPolicy,
    n1: ArrayLike,
    k1: ArrayLike,
    n2: ArrayLike,
    k2: ArrayLike,
    t: ArrayLike,
    formations: int,
) -> NDArray[np.float64]:
    """The policy's GLR threshold for pairs of counts, t kicks in the cluster."""
    if policy.threshold == Threshold.HEURISTIC:
        return glr_threshold_heuristic(t, policy.delta)
    return glr_threshold_proven(n1, k1, n2, k2, policy.delta, formations, policy.goal)


def glr_codes(
    policy: DecisionPolicy,
    n1: ArrayLike,
    k1: ArrayLike,
    n2: ArrayLike,
    k2: ArrayLike,
    t: ArrayLike,
    formations: int = 2,
) -> Codes:
    """GLR verdicts for many pairs (never EQUAL: the test is one of order)."""
    z = glr_statistic(n1, k1, n2, k2)
    beta = glr_threshold(policy, n1, k1, n2, k2, t, formations)
    return np.where(z > beta, GREATER, np.where(-z > beta, LESS, UNDECIDED)).astype(np.int8)


def compare_glr(
    policy: DecisionPolicy,
    first: BetaPosterior,
    second: BetaPosterior,
    t: int,
    formations: int = 2,
) -> Comparison:
    """The GLR verdict on one pair, `t` the corner kicks played in the cluster so far."""
    z = float(glr_statistic(first.n, first.k, second.n, second.k))
    beta = float(glr_threshold(policy, first.n, first.k, second.n, second.k, t, formations)[()])
    code = GREATER if z > beta else LESS if -z > beta else UNDECIDED
    relation = ">" if abs(z) > beta else "<="
    detail = f"GLR {abs(z):.2f} {relation} {beta:.2f} ({policy.threshold} threshold)"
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
    formations: int = 2,
    log_evidence: NDArray[np.float64] | None = None,
) -> Codes:
    """The policy's rule on many pairs of counts; `t` the corner kicks of each cluster,
    `formations` how many the cluster compares (the proven thresholds' K).

    The one place where a rule is chosen: the planner, `validate` and the benchmarks all
    judge through here. `exact` (paper rule): no fast path. `log_evidence` (odds rule,
    which judges game pairs, not counts): each pair's (log E+, log E-) from
    `odds.PairEvidence.log_evidence`.
    """
    if policy.rule == Rule.ODDS:
        if log_evidence is None:
            raise InvalidInputError("the odds rule judges the pairs' evidence, none was given")
        return odds_codes(log_evidence, odds_threshold(policy.delta, formations, policy.goal))
    if policy.rule == Rule.GLR:
        return glr_codes(policy, n1, k1, n2, k2, t, formations)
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
    policy: DecisionPolicy,
    first: BetaPosterior,
    second: BetaPosterior,
    t: int,
    formations: int = 2,
) -> Comparison:
    """The policy's rule on one pair, with the detail a person reads (exact)."""
    if policy.rule == Rule.GLR:
        return compare_glr(policy, first, second, t, formations)
    return compare_paper(
        first, second, policy.mass, policy.rope, policy.check_order, policy.hdi_shortcut
    )


def first_wins_tie(
    a1: ArrayLike,
    b1: ArrayLike,
    a2: ArrayLike,
    b2: ArrayLike,
    tie_break: TieBreak = TieBreak.VARIANCE,
) -> NDArray:
    """At EQUAL, whether formation 1 counts as the better of the pair.

    variance (the paper's rule): the smaller posterior variance wins, then the higher
    posterior mean. mean: the higher posterior mean wins, then the smaller variance.
    Then formation 1 (the first by name). For rates below 0.5 and equal games the
    paper's rule picks the lower mean, since a Beta's variance grows with its mean there.
    """
    mean1, var1 = mean_variance(a1, b1)
    mean2, var2 = mean_variance(a2, b2)
    by_mean = np.where(mean1 != mean2, mean1 > mean2, var1 <= var2)
    by_variance = np.where(var1 != var2, var1 < var2, mean1 >= mean2)
    return by_mean if tie_break == TieBreak.MEAN else by_variance
