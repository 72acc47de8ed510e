"""The odds rule with games as the unit: its error bound holds on overdispersed games,
where the kick-level rule's does not, and it still decides."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.draws import game_rates
from cornerfarm.common.stats.game_odds import GameBets
from cornerfarm.common.stats.odds import PairEvidence

KICKS = 37
RUNS = 2000
LOOK = math.log(1 / 0.05)


def _crossed(kind, pa: float, pb: float, dispersion: float, pairs: int, seed: int) -> float:
    """The share of RUNS whose evidence that a is better ever reached 1 / 0.05."""
    rng = np.random.default_rng(seed)
    evidence = kind.empty(RUNS, 2)
    rows = np.arange(RUNS)
    ever = np.zeros(RUNS, dtype=bool)
    n = np.full(RUNS, KICKS)
    for _ in range(pairs):
        ka, kb = (
            rng.binomial(KICKS, game_rates(rng, np.full(RUNS, p), dispersion, KICKS))
            if dispersion > 1
            else rng.binomial(KICKS, p, RUNS)
            for p in (pa, pb)
        )
        evidence.add(rows, 0, n, ka, n, kb)
        ever |= evidence.log_evidence(rows, 0)[:, 0] >= LOOK
    return float(ever.mean())


@pytest.mark.parametrize(
    ("pa", "pb", "dispersion"),
    [(0.3, 0.3, 2.0), (0.05, 0.05, 2.0), (0.28, 0.30, 1.3), (0.3, 0.3, 1.0)],
)
def test_a_wrong_call_stays_within_delta_whatever_the_games_dispersion(
    pa: float, pb: float, dispersion: float
) -> None:
    """2,000 runs of 200 game pairs each, a no better than b: "a better" is reached in at
    most 5% (measured: 1-2%); the 3.5% asserted leaves room for the draw's spread."""
    assert _crossed(GameBets, pa, pb, dispersion, 200, seed=1) <= 0.035


def test_the_kick_level_rule_does_not_hold_on_overdispersed_games() -> None:
    """Why games are the unit for real games: the conditional likelihood of kicks counts
    a game's 37 kicks as 37 independent draws, and on games twice as varied as binomial
    ones its error is several times delta (measured: 17%)."""
    assert _crossed(PairEvidence, 0.3, 0.3, 2.0, 200, seed=1) > 0.10


def test_it_decides_a_real_difference() -> None:
    assert _crossed(GameBets, 0.30, 0.25, 1.3, 300, seed=2) > 0.99


def test_the_series_of_a_cluster_bets_as_the_games_come() -> None:
    rng = np.random.default_rng(4)
    a = [(KICKS, int(k)) for k in rng.binomial(KICKS, 0.3, 40)]
    b = [(KICKS, int(k)) for k in rng.binomial(KICKS, 0.2, 35)]
    whole = GameBets.of_series([a, b])
    one = np.zeros(1, dtype=np.intp)
    step = GameBets.empty(1, 2)
    for (na, ka), (nb, kb) in zip(a, b, strict=False):
        step.add(one, 0, [na], [ka], [nb], [kb])
    assert whole.tables[0, 0] == 35 == step.tables[0, 0]
    assert np.allclose(whole.log_evidence(one, 0), step.log_evidence(one, 0))
    assert whole.log_evidence(one, 0)[0, 0] > whole.log_evidence(one, 0)[0, 1]


def test_impossible_games_are_refused() -> None:
    one = np.zeros(1, dtype=np.intp)
    with pytest.raises(InvalidInputError, match="0 <= k <= n"):
        GameBets.empty(1, 2).add(one, 0, [37], [38], [37], [1])
    with pytest.raises(InvalidInputError, match="n >= 1"):
        GameBets.empty(1, 2).add(one, 0, [0], [0], [37], [1])
