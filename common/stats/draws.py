"""Drawing a game's successes: binomial, or overdispersed as real games are.

One implementation for the synthetic backend (a game of the farm) and the simulator
(thousands of simulated campaigns), so both draw the same games. Pure: the generator
comes in.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def correlation(dispersion: float, kicks: int) -> float:
    """The intra-game correlation rho that makes a game of `kicks` kicks vary `dispersion`
    times the binomial variance: Var = n p (1 - p) (1 + (n - 1) rho)."""
    return min((dispersion - 1.0) / max(kicks - 1, 1), 1.0 - 1e-9)


def game_rates(
    rng: np.random.Generator, rate: ArrayLike, dispersion: float, kicks: int
) -> NDArray[np.float64]:
    """Each game's own rate: Beta with mean `rate` and correlation `correlation(...)`, so
    the game's successes are beta-binomial (the kicks of one game share its rate)."""
    rho = correlation(dispersion, kicks)
    strength = (1.0 - rho) / rho
    clipped = np.clip(np.asarray(rate, dtype=np.float64), 1e-9, 1.0 - 1e-9)
    return rng.beta(clipped * strength, (1.0 - clipped) * strength)


def game_successes(rng: np.random.Generator, kicks: int, rate: float, dispersion: float) -> int:
    """One game's successes: Binomial(kicks, rate) at dispersion 1, else beta-binomial."""
    if dispersion <= 1.0:
        return int(rng.binomial(kicks, rate))
    return int(rng.binomial(kicks, game_rates(rng, rate, dispersion, kicks)))
