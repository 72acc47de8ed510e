"""Beta posteriors and HDIs, checked against an independent mpmath reference."""

from __future__ import annotations

import numpy as np
import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.beta import BetaPosterior, beta_hdi, beta_hdi_many
from cornerfarm.common.stats.compare import paper_codes
from cornerfarm.common.stats.difference import (
    diff_cdf,
    diff_hdi,
    diff_hdi_many,
    diff_pdf,
    normal_diff_hdi,
)

from . import mp_reference as ref

BETA_CASES = [(2, 2), (2, 5000), (5000, 2), (30, 70), (4000, 5000), (2.5, 3.7), (2, 3), (777, 13)]


@pytest.mark.parametrize(("a", "b"), BETA_CASES)
def test_beta_hdi_matches_reference(a: float, b: float) -> None:
    lo, hi = beta_hdi(a, b, 0.95)
    mass, log_ratio = ref.beta_conditions(a, b, lo, hi)
    assert abs(mass - 0.95) < 1e-12
    assert abs(log_ratio) < 1e-9
    rlo, rhi = ref.refine_beta(a, b, lo, hi, 0.95)
    assert abs(lo - rlo) < 1e-9 and abs(hi - rhi) < 1e-9


DIFF_CASES = [
    (2, 2, 2, 2),
    (2, 5000, 2, 5000),
    (5000, 2, 2, 5000),
    (30, 70, 25, 80),
    (2, 50, 5000, 2),
    (2, 2, 5000, 5000),
    (200, 800, 2, 3),
    (2.5, 3.7, 8.1, 2.2),
    (2, 5000, 3, 4000),
    (1000, 4000, 1100, 3900),
    (11, 29, 11, 29),
]


@pytest.mark.parametrize(("a1", "b1", "a2", "b2"), DIFF_CASES)
def test_diff_hdi_matches_reference(a1: float, b1: float, a2: float, b2: float) -> None:
    lo, hi = diff_hdi(a1, b1, a2, b2, 0.95)
    rlo, rhi, mass, log_ratio = ref.refine_diff(a1, b1, a2, b2, lo, hi, 0.95)
    assert abs(mass - 0.95) < 1e-7
    assert abs(log_ratio) < 1e-7
    assert abs(lo - rlo) < 1e-6 and abs(hi - rhi) < 1e-6


def test_diff_hdi_is_antisymmetric_and_vectorised_alike() -> None:
    lo, hi = diff_hdi(30, 70, 25, 80)
    rlo, rhi = diff_hdi(25, 80, 30, 70)
    assert rlo == pytest.approx(-hi, abs=1e-12) and rhi == pytest.approx(-lo, abs=1e-12)
    many = diff_hdi_many([30, 25, 2], [70, 80, 2], [25, 30, 2], [80, 70, 2])
    assert many[0][0] == pytest.approx(lo, abs=1e-12)
    assert many[1][1] == pytest.approx(-lo, abs=1e-12)


@pytest.mark.parametrize(("x", "expected"), [(-1.5, 0.0), (1.5, 1.0)])
def test_diff_cdf_outside_support(x: float, expected: float) -> None:
    assert float(diff_cdf(x, 3, 5, 4, 4)) == expected
    assert float(diff_pdf(x, 3, 5, 4, 4)) == 0.0


def test_diff_pdf_integrates_to_cdf() -> None:
    grid = np.linspace(-0.999, 0.999, 4001)
    pdf = diff_pdf(grid, 3, 9, 5, 6)
    cdf = diff_cdf(grid, 3, 9, 5, 6)
    integral = np.concatenate([[0.0], np.cumsum((pdf[1:] + pdf[:-1]) / 2 * np.diff(grid))])
    assert np.max(np.abs(integral + cdf[0] - cdf)) < 1e-5
    assert float(diff_pdf(0.1, 3, 9, 5, 6)) == pytest.approx(
        float(ref.diff_pdf(0.1, 3, 9, 5, 6)), rel=1e-10
    )


def _random_posteriors(seed: int, size: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    n1 = np.exp(rng.uniform(0, np.log(5e4), size)).astype(int)
    n2 = np.where(rng.random(size) < 0.5, n1, np.exp(rng.uniform(0, np.log(5e4), size)).astype(int))
    p1 = rng.uniform(0, 1, size)
    p2 = np.clip(p1 + rng.normal(0, 0.05, size), 0, 1)
    k1, k2 = rng.binomial(n1, p1), rng.binomial(n2, p2)
    return 2.0 + k1, 2.0 + n1 - k1, 2.0 + k2, 2.0 + n2 - k2


@pytest.mark.parametrize("mass", [0.9, 0.95, 0.99, 0.999, 0.9999])
def test_normal_fast_path_error_stays_within_its_bound(mass: float) -> None:
    a1, b1, a2, b2 = _random_posteriors(int(mass * 1e6), 800)
    lo, hi = diff_hdi_many(a1, b1, a2, b2, mass)
    nlo, nhi, bound = normal_diff_hdi(a1, b1, a2, b2, mass)
    assert np.all(np.abs(nlo - lo) <= bound)
    assert np.all(np.abs(nhi - hi) <= bound)


@pytest.mark.parametrize("mass", [0.9, 0.99, 0.999, 0.9999, 0.999999])
def test_fast_verdicts_are_the_exact_verdicts_at_every_mass(mass: float) -> None:
    """Pairs close to the thresholds (differences of a few ROPE widths), judged with the
    fast path and exactly: the same verdict for every pair, at every ROPE tried. At
    0.999999, beyond the masses of the fast path, both are exact."""
    rng = np.random.default_rng(3)
    size = 600
    n = rng.integers(30, 40_000, size)
    p1 = rng.uniform(0.02, 0.6, size)
    p2 = np.clip(p1 + rng.normal(0, 0.02, size), 0.001, 0.999)
    k1, k2 = rng.binomial(n, p1), rng.binomial(n, p2)
    a1, b1, a2, b2 = 2.0 + k1, 2.0 + n - k1, 2.0 + k2, 2.0 + n - k2
    for rope in ((-0.015, 0.015), (-0.002, 0.002), (-0.05, 0.01)):
        fast = paper_codes(a1, b1, a2, b2, mass, rope)
        exact = paper_codes(a1, b1, a2, b2, mass, rope, exact=True)
        assert np.array_equal(fast, exact), (rope, np.flatnonzero(fast != exact)[:5])


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (1.0, 3.0, (0.0, 1 - 0.05 ** (1 / 3))),
        (3.0, 1.0, (0.05 ** (1 / 3), 1.0)),
        (1.0, 1.0, (0.025, 0.975)),
    ],
)
def test_beta_hdi_of_monotone_densities(a: float, b: float, expected: tuple) -> None:
    assert beta_hdi(a, b) == pytest.approx(expected, abs=1e-12)


def test_posterior_updates_are_exact_and_order_independent() -> None:
    games = [(37, 9), (35, 6), (40, 12), (36, 7)]
    forward = BetaPosterior()
    for n, k in games:
        forward = forward.update(n, k)
    backward = BetaPosterior()
    for n, k in reversed(games):
        backward = backward.update(n, k)
    assert forward == backward
    assert (forward.a, forward.b) == (2 + 34, 2 + 148 - 34)
    assert forward.mean == pytest.approx(36 / 152)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: beta_hdi(0, 2), "positive"),
        (lambda: beta_hdi(2, -1), "positive"),
        (lambda: beta_hdi(0.5, 0.5), "U-shaped"),
        (lambda: beta_hdi(2, 2, mass=1.0), "mass"),
        (lambda: beta_hdi(2, 2, mass=0.0), "mass"),
        (lambda: diff_hdi(2, 2, 0.5, 3), ">= 1"),
        (lambda: diff_hdi(2, 2, 2, 2, mass=1.5), "mass"),
        (lambda: beta_hdi_many([2, float("nan")], [2, 2]), "positive"),
        (lambda: BetaPosterior().update(3, 4), "exceed"),
        (lambda: BetaPosterior().update(-1, 0), "non-negative"),
        (lambda: BetaPosterior(prior_a=0), "positive"),
        (lambda: BetaPosterior().update(2.5, 1), "integer"),
    ],
)
def test_bad_input_is_refused_with_a_clear_error(call, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        call()


@pytest.mark.parametrize(
    ("a1", "b1", "a2", "b2", "mass"),
    [(100, 100, 2, 2, 0.999), (10, 10, 10, 10, 0.9999), (3, 40, 5, 60, 0.999999)],
)
def test_diff_hdi_at_high_mass_matches_reference(
    a1: float, b1: float, a2: float, b2: float, mass: float
) -> None:
    """High masses take the bracketing fallback: still exact, never an exception."""
    lo, hi = diff_hdi(a1, b1, a2, b2, mass)
    rlo, rhi, got_mass, log_ratio = ref.refine_diff(a1, b1, a2, b2, lo, hi, mass)
    assert abs(got_mass - mass) < 1e-6
    assert abs(log_ratio) < 1e-6
    assert abs(lo - rlo) < 1e-6 and abs(hi - rhi) < 1e-6
