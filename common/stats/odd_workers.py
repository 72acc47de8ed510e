"""Odd workers: one worker's success rate on a pairing against each other worker's there.

A lab machine with a broken build, another team binary or a slower CPU can play games
that differ from everyone else's. Per pairing (cluster, formation, opponent), worker w's
games are compared with each other worker u's games of the pairing by the odds rule's
evidence (`odds.py`): w's j-th game, in issue order, is paired with u's j-th game, and
the two-sided mixture of conditional likelihood ratios grows when their rates differ. w
is flagged when its evidence against every other worker on the pairing reaches
`threshold`: a worker that differs from all the others, not one that differs only from
an odd one (which the others' pooled games would make it seem to).

Theorem. Let every corner kick of a pairing's games be an independent Bernoulli draw of
the pairing's rate, whichever worker plays it (every worker honest); let which worker
plays a game, and whether a game is abandoned, not depend on its successes; and look at
a pairing's games only up to its first game not yet folded. Then with P pairings and
thresholds log(2 P max(K, W(t)) / alpha), W(t) the workers seen so far, the chance that
any worker is ever flagged is at most alpha while at most K workers play, and at most
alpha (1 + ln(W / K)) when W > K do.

Proof. For workers w and u on one pairing the tables (w's j-th game, u's j-th game) are
independent and, given their margins, hypergeometric when the rates are equal, so each
side's mixture is a test martingale and Ville's inequality bounds its chance of ever
passing e^c by e^-c (the steps of `odds.odds_threshold`'s proof, with w and u for the two
formations). A flag of w needs its evidence against the first other worker u1 of the
pairing to pass the threshold (the minimum over the others is at most that one), so its
chance is at most 2 e^-c. For the i-th worker to appear the threshold is at least
log(2 P max(K, i) / alpha) from then on: over P pairings its chance of a flag is at most
alpha / max(K, i); summing over i <= W gives the bound.

What it does not say. Two workers broken alike on a pairing do not flag each other;
with only two workers on a pairing, both are flagged when they differ (which one is odd
cannot be told). The kicks of a real game are not independent (games of one seed share
player types): with overdispersed games the evidence grows faster than its proof allows,
and `benchmarks/bench_odd_workers.py` measures the false alarms then.

Pure: the coordinator's engine hands in each pairing's games.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.bounds import check_open_unit
from cornerfarm.common.stats.odds import PairEvidence

Game = tuple[str | None, int, int]
"""(worker, n, k) of one game; worker None: not folded yet (its pairing's games are
read up to there)."""


@dataclass(frozen=True)
class Pairing:
    cluster: str
    formation: str
    opponent: str

    def __str__(self) -> str:
        return f"{self.cluster}/{self.formation}/{self.opponent}"


@dataclass(frozen=True)
class OddWorker:
    """A worker flagged on one pairing, with its evidence."""

    worker: str
    pairing: Pairing
    games: int
    """Game pairs compared with the other worker it is least unlike."""
    rate: float
    others_rate: float
    """Success rates over the compared games: the worker's, and those of the games of the
    other worker it is least unlike, paired with them."""
    log_evidence: float
    threshold: float

    @property
    def direction(self) -> str:
        return "higher" if self.rate > self.others_rate else "lower"

    def to_json(self) -> dict[str, Any]:
        return {
            "worker": self.worker,
            "cluster": self.pairing.cluster,
            "formation": self.pairing.formation,
            "opponent": self.pairing.opponent,
            "games": self.games,
            "rate": round(self.rate, 4),
            "others_rate": round(self.others_rate, 4),
            "log_evidence": round(self.log_evidence, 3),
            "threshold": round(self.threshold, 3),
            "direction": self.direction,
        }

    def line(self) -> str:
        return (
            f"worker {self.worker} on {self.pairing}: success {self.rate:.3f} over "
            f"{self.games} games against {self.others_rate:.3f} of the most alike other "
            f"worker (log evidence {self.log_evidence:.1f} >= {self.threshold:.1f} against "
            "every other)"
        )


def threshold(alpha: float, pairings: int, workers: int, expected: int) -> float:
    """log(2 P max(K, W) / alpha): the log evidence that flags a worker (the theorem)."""
    check_open_unit("alpha", alpha)
    if pairings < 1 or expected < 1:
        raise InvalidInputError("the check needs at least one pairing and one worker")
    return math.log(2.0 * pairings * max(expected, workers) / alpha)


def prefix(games: Iterable[Game]) -> list[tuple[str, int, int]]:
    """The folded games before the first one not yet folded, in issue order."""
    out = []
    for worker, n, k in games:
        if worker is None:
            break
        out.append((worker, n, k))
    return out


@dataclass(frozen=True)
class _Comparison:
    games: int
    rate: float
    others_rate: float
    log_evidence: float


NOTHING = _Comparison(0, 0.0, 0.0, 0.0)


def compare(games: Sequence[tuple[str, int, int]], worker: str, other: str) -> _Comparison:
    """`worker`'s games against `other`'s on one pairing, pair by pair in issue order."""
    own = [(n, k) for w, n, k in games if w == worker]
    theirs = [(n, k) for w, n, k in games if w == other]
    count = min(len(own), len(theirs))
    if count == 0:
        return NOTHING
    evidence = PairEvidence.of_series([own[:count], theirs[:count]])
    log_plus, log_minus = evidence.log_evidence(_ONE_RUN, 0)[0]
    n_own, k_own = map(sum, zip(*own[:count], strict=True))
    n_oth, k_oth = map(sum, zip(*theirs[:count], strict=True))
    return _Comparison(
        count,
        k_own / n_own if n_own else 0.0,
        k_oth / n_oth if n_oth else 0.0,
        float(max(log_plus, log_minus)),
    )


_ONE_RUN = np.zeros(1, dtype=np.intp)
"""The evidence of one run (a farm's pairing is one run of `PairEvidence`)."""


def odd_on(games: Sequence[tuple[str, int, int]], worker: str, cut: float) -> OddWorker | None:
    """`worker`'s flag on one pairing's games read so far, or None: its evidence against
    every other worker there reaches `cut` (shown: its weakest comparison)."""
    others = sorted({w for w, _, _ in games} - {worker})
    weakest: _Comparison | None = None
    for other in others:
        c = compare(games, worker, other)
        if c.log_evidence < cut:
            return None  # it plays like this one: not odd
        if weakest is None or c.log_evidence < weakest.log_evidence:
            weakest = c
    if weakest is None:
        return None
    return OddWorker(worker, Pairing("", "", ""), weakest.games, weakest.rate,
                     weakest.others_rate, weakest.log_evidence, cut)  # fmt: skip


def flagged(
    pairings: dict[Pairing, Sequence[Game]],
    alpha: float,
    expected: int,
    total_pairings: int | None = None,
) -> list[OddWorker]:
    """The workers flagged on each pairing (`pairings`: its games in issue order)."""
    read = {p: prefix(g) for p, g in pairings.items()}
    workers = {w for games in read.values() for w, _, _ in games}
    cut = threshold(alpha, total_pairings or max(len(pairings), 1), len(workers), expected)
    out = []
    for pairing, games in read.items():
        for worker in sorted({w for w, _, _ in games}):
            flag = odd_on(games, worker, cut)
            if flag is not None:
                out.append(dataclasses.replace(flag, pairing=pairing))
    return out
