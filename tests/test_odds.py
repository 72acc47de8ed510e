"""The odds rule: exact tables, the supermartingale step of its proof, and its error.

The proof (`odds.odds_threshold`) rests on one exact step, E[r | margins] <= 1 whenever
the first formation is not better; it is checked here by enumeration (to 1e-9) on every
margin of several tables. The error bound itself is
checked on simulated campaigns whose wrong decisions are counted.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats import odds
from cornerfarm.common.stats.allocation import balanced_picks
from cornerfarm.common.stats.planner import ArmCounts, plan_cluster
from cornerfarm.common.stats.policy import DecisionPolicy, Goal, wrong_pairs
from cornerfarm.common.stats.simulate import simulate


def _conditional(na: int, nb: int, t: int, theta: float) -> dict[int, float]:
    """Fisher's noncentral hypergeometric law of x given the margins, term by term."""
    xs = [x for x in range(na + 1) if 0 <= t - x <= nb]
    weights = {x: math.comb(na, x) * math.comb(nb, t - x) * math.exp(theta * x) for x in xs}
    total = sum(weights.values())
    return {x: w / total for x, w in weights.items()}


@pytest.mark.parametrize(("na", "nb"), [(1, 1), (5, 7), (37, 37), (37, 30), (12, 3)])
def test_a_tables_likelihood_ratio_is_the_conditional_laws(na: int, nb: int) -> None:
    rng = np.random.default_rng(na * 100 + nb)
    for _ in range(10):
        ka, kb = int(rng.integers(0, na + 1)), int(rng.integers(0, nb + 1))
        llr = odds.table_llr(na, ka, nb, kb)[0]
        for g in (0, 17, 40, 63):
            theta = float(odds.LOG_ODDS_GRID[g])
            null = _conditional(na, nb, ka + kb, 0.0)[ka]
            up = _conditional(na, nb, ka + kb, theta)[ka]
            down = _conditional(na, nb, ka + kb, -theta)[ka]
            assert llr[0, g] == pytest.approx(math.log(up / null), abs=1e-9)
            assert llr[1, g] == pytest.approx(math.log(down / null), abs=1e-9)


def test_the_common_rate_drops_out_of_a_tables_law() -> None:
    """Given the margins, x's law depends on the odds ratio alone (step 2 of the proof)."""
    na, nb, t = 6, 4, 5
    for pa, pb in ((0.3, 0.3), (0.6, 0.6), (0.2, 0.1), (0.6923076923, 0.5)):
        joint = {
            x: math.comb(na, x)
            * pa**x
            * (1 - pa) ** (na - x)
            * math.comb(nb, t - x)
            * pb ** (t - x)
            * (1 - pb) ** (nb - t + x)
            for x in range(na + 1)
            if 0 <= t - x <= nb
        }
        total = sum(joint.values())
        theta = math.log(pa / (1 - pa) * (1 - pb) / pb)
        law = _conditional(na, nb, t, theta)
        for x, p in joint.items():
            assert p / total == pytest.approx(law[x], rel=1e-9)


@pytest.mark.parametrize(("na", "nb"), [(1, 1), (3, 5), (37, 37), (20, 37)])
def test_each_factor_has_mean_at_most_one_when_the_first_is_not_better(na: int, nb: int) -> None:
    """Step 3 of the proof, exactly: for theta0 <= 0, E_theta0[r(theta')] <= 1 for every
    theta' > 0 of the grid and every margin t (and = 1 at theta0 = 0)."""
    thetas = odds.LOG_ODDS_GRID[::7]
    for t in range(na + nb + 1):
        xs = [x for x in range(na + 1) if 0 <= t - x <= nb]
        llr = odds.table_llr([na] * len(xs), xs, [nb] * len(xs), [t - x for x in xs])
        for theta0 in (0.0, -0.01, -0.3, -2.0):
            law = _conditional(na, nb, t, theta0)
            for g in range(0, odds.LOG_ODDS_GRID.size, 7):
                mean = sum(law[x] * math.exp(llr[i, 0, g]) for i, x in enumerate(xs))
                assert mean <= 1.0 + 1e-9, (t, theta0, thetas)
                if theta0 == 0.0:
                    assert mean == pytest.approx(1.0, abs=1e-9)
                # the other side, mirrored: evidence that b is better, when it is not
                mirrored = _conditional(na, nb, t, -theta0)
                back = sum(mirrored[x] * math.exp(llr[i, 1, g]) for i, x in enumerate(xs))
                assert back <= 1.0 + 1e-9


def test_the_union_bound_counts_the_tests_that_can_make_an_answer_wrong() -> None:
    assert [wrong_pairs(k, Goal.BEST) for k in (2, 3, 4, 5, 6)] == [1, 2, 3, 4, 5]
    assert [wrong_pairs(k, Goal.RANKING) for k in (2, 3, 4, 5)] == [1, 3, 6, 10]
    assert odds.odds_threshold(0.05, 3, Goal.BEST) == pytest.approx(math.log(40))
    assert odds.odds_threshold(0.05, 5, Goal.BEST) == pytest.approx(math.log(80))
    with pytest.raises(InvalidInputError, match="delta"):
        odds.odds_threshold(1.0, 3, Goal.BEST)
    with pytest.raises(InvalidInputError, match="at least 2"):
        wrong_pairs(1, Goal.BEST)


def test_a_best_formation_is_retired_at_most_delta_of_the_time() -> None:
    """The event goal best's union bound rests on: a fixed best formation b is retired
    only by one of the K - 1 tests "j better than b". Five equal rates make every
    formation a best one, and every retirement such an event: each formation's share of
    retired runs must stay under delta (0.2, so that the share is large enough to tell).
    The odds rule retires each in 5-8% of runs here. Ville's bound is loose, so this
    cannot tell U = K - 1 from a somewhat smaller U (at U = 2 the shares are 13-16%),
    but without a union bound (U = 1: 26-28%) it fails. Proven GLR, which shares U,
    retires under 1.5% even at U = 1, so it is not checked here."""
    runs, formations, delta = 400, 5, 0.2
    policy = DecisionPolicy(rule="odds", allocation="balanced", delta=delta)
    rng = np.random.default_rng(5)
    result = simulate(np.full((runs, formations), 0.2), policy, rng, 2, 700, unit=37)
    shares = result.board.retired().mean(axis=0)
    assert shares.max() < delta, shares
    assert shares.min() > 0.02  # it does retire


def test_bad_tables_are_refused_with_the_reason() -> None:
    with pytest.raises(InvalidInputError, match="0 <= k <= n"):
        odds.table_llr(37, 38, 37, 1)


def test_large_games_are_computed_table_by_table_alike() -> None:
    """Games above the lookup's size (a campaign allows 10,000 kicks) give the same ratios
    as the lookup would."""
    big = odds.LOOKUP_KICKS + 50
    direct = odds.table_llr([big, big, 37], [40, 200, 5], [big, 30, 37], [55, 3, 9])
    assert direct[0] == pytest.approx(odds._lookup(big, big)[95, 40], abs=1e-9)
    assert direct[1] == pytest.approx(odds._lookup(big, 30)[203, 200], abs=1e-9)
    assert direct[2] == pytest.approx(odds._lookup(37, 37)[14, 5], abs=1e-12)


def test_pair_index_follows_combinations() -> None:
    for k in range(2, 7):
        pairs = list(itertools.combinations(range(k), 2))
        assert [odds.pair_index(i, j, k) for i, j in pairs] == list(range(len(pairs)))


def test_the_error_bound_holds_on_simulated_campaigns() -> None:
    """delta = 0.2 so that the count of wrong answers is large enough to tell: equal
    rates (either answer is right, but each side alone must stay under delta / U) and a
    close pair (the wrong answer must stay under delta), 1,000 runs each."""
    policy = DecisionPolicy(rule="odds", allocation="balanced", delta=0.2)
    rng = np.random.default_rng(11)
    runs = 1000
    tie = simulate(np.full((runs, 2), 0.2), policy, rng, 2, 800, unit=37)
    first = tie.board.better[:, 0, 1].mean()
    second = tie.board.better[:, 1, 0].mean()
    assert first < 0.2 and second < 0.2
    close = simulate(np.tile([0.2, 0.23], (runs, 1)), policy, rng, 2, 800, unit=37)
    assert close.board.better[:, 0, 1].mean() < 0.2
    assert close.board.better[:, 1, 0].mean() > 0.8  # and it does decide


def test_a_wrong_threshold_would_be_caught() -> None:
    """The same equal rates, with decisions 1.3 nats below log(1 / delta): more than delta
    of the runs would decide, so the test above can fail."""
    rng = np.random.default_rng(11)
    runs, games = 600, 300
    evidence = odds.PairEvidence.empty(runs, 2)
    ka = rng.binomial(37, 0.2, (runs, games))
    kb = rng.binomial(37, 0.2, (runs, games))
    ever = np.zeros(runs, dtype=bool)
    rows = np.arange(runs)
    full = np.full(runs, 37)
    for g in range(games):
        evidence.add(rows, 0, full, ka[:, g], full, kb[:, g])
        ever |= evidence.log_evidence(rows, 0)[:, 0] >= math.log(1 / 0.2) - 1.3
    assert ever.mean() > 0.2


def test_balanced_picks_give_the_fewest_games_first() -> None:
    picks = balanced_picks([[3, 1, 1], [0, 0, 5]], [[True, True, True], [True, False, True]], 4)
    assert picks.tolist() == [[1, 2, 1, 2], [0, 0, 0, 0]]
    with pytest.raises(InvalidInputError, match="active"):
        balanced_picks([[1, 1]], [[False, False]], 1)


def test_the_planner_pairs_games_by_issue_order_and_names_its_evidence() -> None:
    policy = DecisionPolicy(rule="odds", allocation="balanced")
    strong = ((37, 15),) * 12
    weak = ((37, 4),) * 12
    arms = {
        "F1": ArmCounts(12, 444, 180, strong),
        "F2": ArmCounts(12, 444, 48, weak),
    }
    plan = plan_cluster("c", arms, {}, [], policy, np.random.default_rng(0), capacity=2)
    assert plan.finished and plan.association is not None
    assert plan.association.formation == "F1"
    (verdict,) = plan.decided
    assert (verdict.better, verdict.worse) == ("F1", "F2")
    assert "over 12 game pairs" in verdict.detail
    # F2's games not yet in: nothing is paired, nothing decided, the next games balance
    early = {"F1": ArmCounts(12, 444, 180, strong), "F2": ArmCounts(0, 0, 0, ())}
    plan = plan_cluster("c", early, {"F2": 1}, [], policy, np.random.default_rng(0), 3)
    assert not plan.decided and plan.schedule == ("F2", "F2", "F2")


def test_the_planner_refuses_games_that_do_not_add_up() -> None:
    policy = DecisionPolicy(rule="odds")
    bad = {"F1": ArmCounts(1, 37, 5, ((37, 5), (37, 2))), "F2": ArmCounts(0, 0, 0)}
    with pytest.raises(InvalidInputError, match="at most its 1 games"):
        plan_cluster("c", bad, {}, [], policy, np.random.default_rng(0), 1)
    worse = {"F1": ArmCounts(1, 37, 5, ((37, 40),)), "F2": ArmCounts(0, 0, 0)}
    with pytest.raises(InvalidInputError, match="0 <= k <= n"):
        plan_cluster("c", worse, {}, [], policy, np.random.default_rng(0), 1)
