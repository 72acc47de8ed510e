"""Exact EMD: checked against an assignment solver (integer counts) and HiGHS (fractions)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents import emd as emd_module
from cornerfarm.common.opponents.emd import GroundDistance, emd, emd_linprog
from cornerfarm.common.opponents.partition import default_partition

GROUND = default_partition().ground_distance()
SOLVER = GroundDistance(GROUND)


def random_counts(rng: np.random.Generator) -> np.ndarray:
    """11 players over the 19 blocks, bunched as real defences are."""
    return rng.multinomial(11, rng.dirichlet(np.full(19, 0.3)))


def random_mean(rng: np.random.Generator) -> np.ndarray:
    corners = int(rng.integers(1, 40))
    base = rng.dirichlet(np.full(19, 0.3))
    return sum(rng.multinomial(11, base) for _ in range(corners)) / corners


def assignment_emd(a: np.ndarray, b: np.ndarray) -> float:
    """Independent exact EMD for integer counts: match the 11 players one to one."""
    rows, cols = np.repeat(np.arange(19), a), np.repeat(np.arange(19), b)
    cost = GROUND[np.ix_(rows, cols)]
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].sum() / a.sum())


@pytest.mark.parametrize("seed", range(8))
def test_integer_counts_match_the_assignment_solver(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(40):
        a, b = random_counts(rng), random_counts(rng)
        assert SOLVER.emd(a, b) == pytest.approx(assignment_emd(a, b), abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_mean_distributions_match_highs(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(25):
        a, b = random_mean(rng), random_mean(rng)
        assert SOLVER.emd(a, b) == pytest.approx(emd_linprog(a, b, GROUND), abs=1e-9)


def test_moving_one_player_costs_the_distance_over_eleven() -> None:
    a = np.zeros(19)
    a[0], a[-1] = 10, 1
    b = a.copy()
    b[-1], b[14] = 0, 1
    assert emd(a, b, GROUND) == pytest.approx(GROUND[18, 14] / 11)


def test_uniform_ground_distance_gives_total_variation() -> None:
    """With every distance 1 (many ties, degenerate pivots) EMD = half the L1 difference."""
    ground = 1.0 - np.eye(19)
    rng = np.random.default_rng(7)
    for _ in range(50):
        a, b = random_mean(rng), random_mean(rng)
        assert emd(a, b, ground) == pytest.approx(np.abs(a - b).sum() / 2 / 11, abs=1e-9)


def test_a_distance_symmetric_zero_on_itself_and_triangular() -> None:
    rng = np.random.default_rng(3)
    xs = [random_mean(rng) for _ in range(12)]
    for a in xs:
        assert SOLVER.emd(a, a) == 0.0
        for b in xs:
            assert SOLVER.emd(a, b) == pytest.approx(SOLVER.emd(b, a), abs=1e-12)
            for c in xs[:4]:
                assert SOLVER.emd(a, c) <= SOLVER.emd(a, b) + SOLVER.emd(b, c) + 1e-9


def test_the_highs_fallback_gives_the_same_answer(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(11)
    pairs = [(random_mean(rng), random_mean(rng)) for _ in range(10)]
    exact = [SOLVER.emd(a, b) for a, b in pairs]
    monkeypatch.setattr(emd_module, "MAX_PIVOTS_PER_CELL", 0)
    assert [SOLVER.emd(a, b) for a, b in pairs] == pytest.approx(exact, abs=1e-9)


@pytest.mark.parametrize(
    ("a", "b", "message"),
    [
        ([1.0] * 19, [1.0] * 18, "19 entries"),
        ([1.0] * 19, [2.0] * 19, "same total mass"),
        ([-1.0, 2.0] + [1.0] * 17, [1.0] * 19, "non-negative"),
    ],
)
def test_bad_histograms_are_refused(a: list[float], b: list[float], message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        SOLVER.emd(a, b)


@pytest.mark.parametrize(
    ("ground", "message"), [([[0.0, 1.0]], "square"), ([[0.0, -1.0], [-1.0, 0.0]], "negative")]
)
def test_bad_ground_distances_are_refused(ground: list[list[float]], message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        GroundDistance(ground)
