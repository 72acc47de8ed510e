"""The hierarchical Beta-Binomial pooling: its estimate of kappa, its exact posteriors,
and the Selector's use of it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents.distance import Distance, TeamMetric
from cornerfarm.common.opponents.partition import default_partition
from cornerfarm.common.stats.association import Association, AssociationReason
from cornerfarm.common.stats.pooling import (
    KAPPA_MAX,
    cluster_mean,
    log_marginal,
    pool,
    pooling_strength,
)
from cornerfarm.selector.placement import Evidence, Member, place

PRIOR = (2.0, 2.0)


def simulated(kappa: float, teams: int, n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    means = rng.uniform(0.05, 0.4, teams)
    p = rng.beta(means * kappa, (1 - means) * kappa)
    return means, np.full(teams, n), rng.binomial(n, p)


@pytest.mark.parametrize("kappa", [20.0, 200.0])
def test_kappa_is_recovered_from_simulated_teams(kappa: float) -> None:
    estimates = [pooling_strength(*simulated(kappa, 200, 3000, seed)) for seed in range(5)]
    assert kappa / 2 < float(np.median(estimates)) < kappa * 2, estimates


def test_alike_teams_pool_fully_and_too_few_teams_pool_to_the_cluster() -> None:
    rng = np.random.default_rng(1)
    means = np.full(100, 0.2)
    n = np.full(100, 500)
    assert pooling_strength(means, n, rng.binomial(n, 0.2)) > 1e3  # no spread beyond binomial
    assert pooling_strength(means[:1], n[:1], np.array([100])) == KAPPA_MAX


def test_the_marginal_likelihood_matches_scipys_beta_binomial() -> None:
    means, n, k = simulated(30.0, 20, 200, seed=2)
    for a, b in [(5.0, 50.0), (50.0, 500.0)]:
        ours = log_marginal(b, means, n, k) - log_marginal(a, means, n, k)
        reference = sum(
            stats.betabinom.logpmf(ki, ni, m * b, (1 - m) * b)
            - stats.betabinom.logpmf(ki, ni, m * a, (1 - m) * a)
            for m, ni, ki in zip(means, n, k, strict=True)
        )
        assert ours == pytest.approx(reference, rel=1e-9, abs=1e-9)


def test_a_pooled_posterior_is_the_exact_one_given_kappa() -> None:
    clusters = {"t1": "c", "t2": "c", "t3": "c"}
    team_counts = {("t1", "F1"): (300, 120), ("t2", "F1"): (300, 30), ("t3", "F1"): (300, 60)}
    cluster_counts = {("c", "F1"): (900, 210)}
    kappa, estimates = pool(PRIOR, clusters, cluster_counts, team_counts)
    t1 = estimates["t1", "F1"]
    mu = cluster_mean(PRIOR, (900, 210), (300, 120))
    assert t1.cluster_mean == pytest.approx(mu) == pytest.approx((2 + 90) / (4 + 600))

    def density(p: float) -> float:  # the hierarchical model's posterior, unnormalised
        prior = stats.beta.pdf(p, mu * kappa, (1 - mu) * kappa)
        return prior * stats.binom.pmf(120, 300, p)

    mass = integrate.quad(density, 0, 1, points=[0.4], limit=200)[0]
    mean = integrate.quad(lambda p: p * density(p), 0, 1, points=[0.4], limit=200)[0] / mass
    assert t1.mean == pytest.approx(mean, rel=1e-6)
    assert min(0.4, mu) < t1.mean < max(0.4, mu)  # between its own rate and its cluster's
    assert t1.raw_mean == pytest.approx(0.4)


def test_counts_beyond_the_clusters_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="exceed its cluster's"):
        cluster_mean(PRIOR, (10, 2), (20, 5))


# --- the Selector -----------------------------------------------------------------------

MEMBERS = tuple(Member(f"t{i}", "c1") for i in range(1, 9))
ASSOCIATIONS = (
    Association("c1", "F1", 0.30, (0.28, 0.32), 1.5, 400, AssociationReason.DECIDED, ("F1",)),
)
FORMATIONS = {"F1": {"name": "F1"}, "F2": {"name": "F2"}}
METRIC = TeamMetric(Distance.BLOCKS, default_partition())


def campaign(t1_f1: float, t1_f2: tuple[int, int]) -> dict:
    """Eight teams of one cluster: F1 wins for all but perhaps t1, whose F1 rate is
    `t1_f1` over 370 kicks and whose F2 games are `t1_f2`."""
    rng = np.random.default_rng(3)
    team_counts = {}
    for i in range(1, 9):
        rate_f1 = rng.uniform(0.25, 0.35) if i > 1 else t1_f1
        team_counts[f"t{i}", "F1"] = (370, int(370 * rate_f1))
        team_counts[f"t{i}", "F2"] = t1_f2 if i == 1 else (370, int(370 * rng.uniform(0.1, 0.2)))
    cluster_counts = {
        ("c1", f): tuple(sum(c[j] for (_, g), c in team_counts.items() if g == f) for j in (0, 1))
        for f in ("F1", "F2")
    }
    return pool(PRIOR, {m.name: "c1" for m in MEMBERS}, cluster_counts, team_counts)[1]


def test_a_team_whose_own_games_say_otherwise_gets_its_own_formation() -> None:
    estimates = campaign(0.1, (370, 185))  # t1: F2 at 0.5, F1 at 0.1
    got = place("t1", None, MEMBERS, ASSOCIATIONS, FORMATIONS, METRIC, estimates=estimates)
    assert (got.formation, got.evidence) == ("F2", Evidence.TEAM)
    assert got.pooled[0][0] == "F2" and got.reason == "the cluster's formation is F1"
    assert "decided by its own games" in got.describe()
    other = place("t2", None, MEMBERS, ASSOCIATIONS, FORMATIONS, METRIC, estimates=estimates)
    assert (other.formation, other.evidence) == ("F1", Evidence.CLUSTER)
    assert math.isclose(other.mean or 0, 0.30)  # the cluster's own figures stay


def test_a_team_with_little_evidence_keeps_its_clusters_formation() -> None:
    estimates = campaign(0.3, (10, 6))  # F2 at 0.6, but over ten kicks
    got = place("t1", None, MEMBERS, ASSOCIATIONS, FORMATIONS, METRIC, estimates=estimates)
    assert got.formation == "F1"


def test_a_team_alone_in_its_cluster_keeps_its_own_posterior() -> None:
    _, estimates = pool(
        PRIOR,
        {"solo": "c1", "t1": "c2", "t2": "c2"},
        {("c1", "F1"): (370, 111), ("c2", "F1"): (740, 100)},
        {("solo", "F1"): (370, 111), ("t1", "F1"): (370, 40), ("t2", "F1"): (370, 60)},
    )
    solo = estimates["solo", "F1"]
    assert (solo.a, solo.b) == (2 + 111, 2 + 259)
    assert estimates["t1", "F1"].cluster_mean == pytest.approx((2 + 60) / (4 + 370))
