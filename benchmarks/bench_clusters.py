"""Clusters as a farm plays them: several opponents per cluster, overdispersed games.

Part 7 of `bench_decision.py` (also runnable alone). Every case is a cluster whose
formations meet its opponents in turn (`allocation.opponent_turn`, the coordinator's
order), in games of 37 corner kicks, two games at a time (the planner's decision step,
through `simulate.simulate`); dispersion 1.3 and 2.0 draw each game's rate from a Beta,
so that its successes vary that many times the binomial variance (real games: about
1.3, docs/measured.md#dispersion-of-real-games). For each rule, at delta 0.05 and 0.01
(the paper's rule at its 95% HDI): the error (a decided tie: either decision) with its
95% Wilson interval over enough runs that its upper end can fall below delta, the share
of runs decided, the mean games, and for each cluster of several opponents its games as
a ratio to the same rule's on the cluster's average rates played as one opponent.

    python benchmarks/bench_clusters.py [--runs 1000] [--seed 1] [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cornerfarm.common.stats.policy import DecisionPolicy
from cornerfarm.common.stats.simulate import simulate

KICKS = 37
IN_FLIGHT = 2
BUDGET = 3000
"""Games per cluster before it ends at its budget (a tie runs to it)."""
DISPERSIONS = (1.0, 1.3, 2.0)
DELTAS = (0.05, 0.01)


@dataclass(frozen=True)
class Case:
    name: str
    rates: tuple[tuple[float, ...], ...]
    """Per formation, its rate against each opponent."""
    single: str | None = None
    """The case of this one's average rates against one opponent."""

    @property
    def truth(self) -> np.ndarray:
        return np.array(self.rates, dtype=np.float64)

    @property
    def tie(self) -> bool:
        means = self.truth.mean(axis=1)
        return bool(np.isclose(means.max(), np.sort(means)[-2]))


CASES = (
    Case(".60/.10 vs .58/.08", ((0.60, 0.10), (0.58, 0.08)), ".35 vs .33"),
    Case(".35 vs .33", ((0.35,), (0.33,))),
    Case(".30/.10 vs .28/.08", ((0.30, 0.10), (0.28, 0.08)), ".20 vs .18"),
    Case(".20 vs .18", ((0.20,), (0.18,))),
    Case(".90/.10 vs .88/.08", ((0.90, 0.10), (0.88, 0.08)), ".50 vs .48"),
    Case(".50 vs .48", ((0.50,), (0.48,))),
    Case("tie .60/.10 vs .60/.10", ((0.60, 0.10), (0.60, 0.10)), "tie .35 vs .35"),
    Case("tie .35 vs .35", ((0.35,), (0.35,))),
    Case(
        "3 opponents, 3 formations",
        ((0.45, 0.25, 0.05), (0.42, 0.22, 0.04), (0.40, 0.20, 0.03)),
        ".25/.227/.21",
    ),
    Case(".25/.227/.21", ((0.25,), (0.2267,), (0.21,))),
    Case(".25/.24/.22 (paper's close case)", ((0.25,), (0.24,), (0.22,))),
)
RULES = {
    "paper + blocks of 10": {"rule": "paper", "allocation": "blocks", "block_games": 10},
    "GLR proven + top-two": {"rule": "glr", "allocation": "top-two"},
    "odds, kicks + balanced": {"rule": "odds", "allocation": "balanced", "unit": "kick"},
    "odds, games + balanced": {"rule": "odds", "allocation": "balanced", "unit": "game"},
}


@dataclass(frozen=True)
class Cell:
    case: str
    rule: str
    delta: float | None
    dispersion: float
    runs: int
    wrong: int
    decided: float
    games: float

    @property
    def interval(self) -> tuple[float, float]:
        return wilson(self.wrong, self.runs)


def wilson(errors: int, runs: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of `errors` in `runs`."""
    p = errors / runs
    centre = (p + z * z / (2 * runs)) / (1 + z * z / runs)
    half = z * np.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs)) / (1 + z * z / runs)
    return max(0.0, centre - half), min(1.0, centre + half)


def play(case: Case, settings: dict, delta: float | None, dispersion: float, runs: int,
         rng: np.random.Generator) -> Cell:  # fmt: skip
    policy = DecisionPolicy(**settings, max_games=BUDGET, **({"delta": delta} if delta else {}))
    truth = np.broadcast_to(case.truth, (runs, *case.truth.shape)).copy()
    per_step = policy.block_games if policy.allocation == "blocks" else IN_FLIGHT
    result = simulate(
        truth, policy, rng, per_step, 10**6, max_samples=BUDGET * KICKS, unit=KICKS,
        dispersion=dispersion,
    )  # fmt: skip
    decided = result.steps > 0
    best = int(np.argmax(case.truth.mean(axis=1)))
    wrong = decided if case.tie else decided & (result.chosen != best)
    games = result.n.sum(axis=1) / KICKS
    return Cell(case.name, "", delta, dispersion, runs, int(wrong.sum()), float(decided.mean()),
                float(games.mean()))  # fmt: skip


def run(runs: int, rng: np.random.Generator, progress: bool = True) -> list[Cell]:
    cells = []
    for case in CASES:
        for rule, settings in RULES.items():
            for delta in (None,) if settings["rule"] == "paper" else DELTAS:
                for dispersion in DISPERSIONS:
                    started = time.monotonic()
                    # enough runs that the interval's upper end can fall below delta
                    count = max(runs, int(np.ceil(20.0 / delta))) if delta else runs
                    cell = play(case, settings, delta, dispersion, count, rng)
                    cell = Cell(**{**cell.__dict__, "rule": rule})
                    cells.append(cell)
                    if progress:
                        print(f"  {line(cell)} ({time.monotonic() - started:.0f} s)", flush=True)
    return cells


def line(cell: Cell) -> str:
    lo, hi = cell.interval
    what = "decided tie" if cell.case.startswith("tie") else "wrong"
    delta = "95% HDI" if cell.delta is None else f"delta {cell.delta}"
    return (
        f"{cell.case:<34} {cell.rule:<24} {delta:<10} disp {cell.dispersion:<4} "
        f"{what} {cell.wrong / cell.runs:6.2%} [{lo:.2%}, {hi:.2%}] of {cell.runs}, "
        f"decided {cell.decided:5.1%}, {cell.games:6.0f} games"
    )


def markdown(cells: list[Cell]) -> str:
    """The tables docs/measured.md shows: every cell, then the targets' summary."""
    by_key = {(c.case, c.rule, c.delta, c.dispersion): c for c in cells}
    out = [
        "| case | rule | delta | dispersion | wrong (tie: decided) [95% interval] | runs "
        "| decided | games | games / as one opponent |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    singles = {c.name: c.single for c in CASES}
    for c in cells:
        lo, hi = c.interval
        ratio = ""
        single = singles.get(c.case)
        if single is not None and (single, c.rule, c.delta, c.dispersion) in by_key:
            base = by_key[(single, c.rule, c.delta, c.dispersion)]
            ratio = f"{c.games / base.games:.2f}"
        delta = "(95% HDI)" if c.delta is None else f"{c.delta}"
        out.append(
            f"| {c.case} | {c.rule} | {delta} | {c.dispersion} | {c.wrong / c.runs:.2%} "
            f"[{lo:.2%}, {hi:.2%}] | {c.runs} | {c.decided:.1%} | {c.games:.0f} | {ratio} |"
        )
    out += [
        "",
        "| rule | delta | dispersion | worst error's upper end (case) | error <= delta "
        "| ties decided, upper end (<= 2 delta allowed) | worst games / as one opponent |",
        "|---|---|---|---|---|---|---|",
    ]
    for rule in RULES:
        for delta in (None, *DELTAS):
            for dispersion in DISPERSIONS:
                mine = [c for c in cells if (c.rule, c.delta, c.dispersion) ==
                        (rule, delta, dispersion)]  # fmt: skip
                if not mine:
                    continue
                apart = [c for c in mine if not c.case.startswith("tie")]
                ties = [c for c in mine if c.case.startswith("tie")]
                worst = max(apart, key=lambda c: c.interval[1])
                hi = worst.interval[1]
                tie_hi = max((c.interval[1] for c in ties), default=0.0)
                ratios = [
                    c.games / by_key[(singles[c.case], rule, delta, dispersion)].games
                    for c in apart
                    if singles.get(c.case) and (singles[c.case], rule, delta, dispersion) in by_key
                ]
                met = "-" if delta is None else ("met" if hi <= delta else "not met")
                out.append(
                    f"| {rule} | {'(95% HDI)' if delta is None else delta} | {dispersion} | "
                    f"{hi:.2%} ({worst.case}) | {met} | {tie_hi:.2%} | "
                    f"{max(ratios):.2f} |"
                )
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--markdown", type=Path, metavar="OUT.md", help="the tables, for docs")
    args = parser.parse_args()
    cells = run(args.runs, np.random.default_rng(args.seed))
    text = markdown(cells)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
