"""How much more a pairing's games vary than binomial games would: overdispersion.

If every corner kick of a pairing (cluster, formation, opponent) were an independent draw
of one rate p, a game's successes would be Binomial(n, p) and Pearson's statistic
X^2 = sum_g (k_g - n_g p^)^2 / (n_g p^ (1 - p^)), p^ the pairing's pooled rate, would be
about chi-square with G - 1 degrees of freedom. Its ratio to G - 1, the dispersion
index, is about 1 then; kicks of one game that share something (the players' types a
seed draws) make it larger: a beta-binomial game of correlation rho has
1 + (n - 1) rho. Pooled over pairings, the statistics and their degrees of freedom add
up. Pure: counts in, a summary out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from scipy import stats


@dataclass(frozen=True)
class PairingDispersion:
    pairing: tuple[str, ...]
    games: int
    rate: float
    chi2: float
    dof: int

    @property
    def index(self) -> float:
        return self.chi2 / self.dof

    @property
    def p_value(self) -> float:
        """P(X^2 this large or larger) if its games were binomial."""
        return float(stats.chi2.sf(self.chi2, self.dof))


@dataclass(frozen=True)
class Dispersion:
    pairings: tuple[PairingDispersion, ...]
    """Pairings with at least two games and a rate strictly between 0 and 1."""
    skipped: int
    """Pairings with fewer games, or no success or no failure (no spread to measure)."""

    @property
    def chi2(self) -> float:
        return sum(p.chi2 for p in self.pairings)

    @property
    def dof(self) -> int:
        return sum(p.dof for p in self.pairings)

    @property
    def index(self) -> float:
        return self.chi2 / self.dof if self.dof else float("nan")

    @property
    def p_value(self) -> float:
        return float(stats.chi2.sf(self.chi2, self.dof)) if self.dof else float("nan")

    def interval(self, mass: float = 0.95) -> tuple[float, float]:
        """A `mass` interval of the index, as a scaled chi-square's (X^2 / phi ~ chi2)."""
        if not self.dof:
            return float("nan"), float("nan")
        tail = (1.0 - mass) / 2.0
        return (
            self.chi2 / float(stats.chi2.ppf(1.0 - tail, self.dof)),
            self.chi2 / float(stats.chi2.ppf(tail, self.dof)),
        )


def dispersion(games: Mapping[tuple[str, ...], Sequence[tuple[int, int]]]) -> Dispersion:
    """Each pairing's (n, k) games -> its Pearson statistic, and the pooled one."""
    rows = []
    skipped = 0
    for pairing, played in sorted(games.items()):
        kicks = sum(n for n, _ in played)
        wins = sum(k for _, k in played)
        if len(played) < 2 or kicks == 0 or wins in (0, kicks):
            skipped += 1
            continue
        rate = wins / kicks
        chi2 = sum((k - n * rate) ** 2 / (n * rate * (1.0 - rate)) for n, k in played if n > 0)
        rows.append(PairingDispersion(pairing, len(played), rate, chi2, len(played) - 1))
    return Dispersion(tuple(rows), skipped)
