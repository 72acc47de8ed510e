"""The paper's system validation (Section 6.3): can the engine order known success rates?

Pairs of true rates (theta1, theta2) are drawn so that their difference falls in
0.01-wide bins, `pairs_per_bin` pairs per bin; the first bin, [0, 0.01), stands for
"equal". Each step plays n Bernoulli samples (corner kicks) per formation (blocks), or
2n samples shared out by Top-Two Thompson sampling, folds them into the Beta posteriors,
and lets the decision rule judge every still-undecided pair: each pair is a simulated
cluster of two formations, played by `simulate.simulate` through the planner's own
decision step. A pair is correctly ordered when the formation the rule calls better (at
"equal": the one the tie-break names, by default the smaller posterior variance) has the
higher true rate, wrongly
ordered otherwise, undecided when no verdict came within `max_steps` steps.

Beyond the paper: with `games` each sample is a game of that many kicks; `opponents` > 1
makes each pair a cluster of that many opponents, each formation's rate against one
being its own rate plus the opponent's offset (uniform in +-`spread`, the same for both
formations, so the better one is better against each), met in turn as the coordinator
plays them; `dispersion` > 1 draws overdispersed games (`simulate.simulate`).

Every random draw comes from one generator seeded with `seed`, so a run is reproducible
bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.compare import EQUAL, GREATER, LESS, UNDECIDED
from cornerfarm.common.stats.policy import Allocation, DecisionPolicy, Rule
from cornerfarm.common.stats.simulate import Progress, simulate

BIN_WIDTH = 0.01
THETA_RANGE = (0.05, 0.6)
"""The lower true rate of a pair is uniform in this range (corner-kick success rates)."""


@dataclass(frozen=True)
class ValidationSettings:
    n: int = 20
    """Samples (corner kicks) per formation per step."""
    max_steps: int = 50
    pairs_per_bin: int = 10
    bins: int = 10
    rule: Rule = Rule.PAPER
    allocation: Allocation = Allocation.BLOCKS
    seed: int = 0
    games: int = 0
    """Kicks per game; 0: each sample is one kick (the paper's validation)."""
    opponents: int = 1
    spread: float = 0.2
    """With several opponents: each one's offset to the rates is uniform in +-spread."""
    dispersion: float = 1.0
    policy: DecisionPolicy = field(default_factory=DecisionPolicy)
    """Prior, mass, ROPE, check order, HDI shortcut, delta and top-two beta come from here;
    its rule and allocation are replaced by the two fields above (`decision`)."""

    def __post_init__(self) -> None:
        for name in ("n", "max_steps", "pairs_per_bin", "bins", "opponents"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.games, int) or self.games < 0 or self.games == 1:
            raise InvalidInputError(
                f"games must be 0 (kicks) or at least 2 kicks, got {self.games!r}"
            )
        if not 0.0 <= self.spread <= 0.5:
            raise InvalidInputError(f"spread must be within [0, 0.5], got {self.spread!r}")
        if not 1.0 <= self.dispersion <= 36.0:
            raise InvalidInputError(f"dispersion must be within [1, 36], got {self.dispersion!r}")
        if not self.games and (self.opponents > 1 or self.dispersion > 1.0):
            raise InvalidInputError(
                "several opponents and overdispersed games are played as games: give games "
                "(kicks per game, e.g. 37)"
            )
        decision = dataclasses.replace(self.policy, rule=self.rule, allocation=self.allocation)
        object.__setattr__(self, "rule", decision.rule)
        object.__setattr__(self, "allocation", decision.allocation)
        if THETA_RANGE[1] + self.bins * BIN_WIDTH > 1.0:
            top = round((1.0 - THETA_RANGE[1]) / BIN_WIDTH)
            raise InvalidInputError(
                f"bins must be at most {top}, so that every true rate stays below 1; "
                f"got {self.bins}"
            )

    @property
    def decision(self) -> DecisionPolicy:
        """The policy the pairs are decided by."""
        return dataclasses.replace(self.policy, rule=self.rule, allocation=self.allocation)

    def to_json(self) -> dict:
        p = self.policy
        return {
            "n": self.n,
            "max_steps": self.max_steps,
            "pairs_per_bin": self.pairs_per_bin,
            "bins": self.bins,
            "bin_width": BIN_WIDTH,
            "theta_range": list(THETA_RANGE),
            "rule": self.rule,
            "allocation": self.allocation,
            "seed": self.seed,
            "prior": list(p.prior),
            "mass": p.mass,
            "rope": list(p.rope),
            "check_order": p.check_order,
            "hdi_shortcut": p.hdi_shortcut,
            "delta": p.delta,
            "threshold": p.threshold,
            "tie_break": p.tie_break,
            "top_two_beta": p.top_two_beta,
            "unit": p.unit,
            "games": self.games,
            "opponents": self.opponents,
            "spread": self.spread,
            "dispersion": self.dispersion,
        }


@dataclass(frozen=True)
class BinResult:
    low: float
    high: float
    label: str
    pairs: int
    correct: float
    """Rate of pairs correctly ordered."""
    wrong: float
    undecided: float
    equal: float
    """Rate of pairs judged "equal" (counted in correct or wrong by the variance rule)."""
    mean_steps: float | None
    """Mean steps to a decision over decided pairs (None if none decided)."""
    max_steps: int | None


@dataclass(frozen=True)
class ValidationReport:
    settings: ValidationSettings
    bins: tuple[BinResult, ...]
    pair_bin: NDArray[np.intp]
    """Per pair: its bin; with the two arrays below, what the plot draws."""
    pair_steps: NDArray[np.int64]
    """Per pair: steps to its decision (0 = undecided)."""
    pair_outcome: NDArray[np.int8]
    """Per pair: 1 correct, -1 wrong, 0 undecided."""

    def to_json(self) -> dict:
        return {"settings": self.settings.to_json(), "bins": [asdict(b) for b in self.bins]}


def draw_pairs(settings: ValidationSettings, rng: np.random.Generator) -> tuple[NDArray, ...]:
    """(theta1, theta2, bin) for every pair; which of the two is higher is random."""
    bins = np.repeat(np.arange(settings.bins), settings.pairs_per_bin)
    gap = (bins + rng.random(bins.size)) * BIN_WIDTH
    low = rng.uniform(*THETA_RANGE, size=bins.size)
    high = np.minimum(low + gap, 1.0)
    swap = rng.random(bins.size) < 0.5
    return np.where(swap, high, low), np.where(swap, low, high), bins


def run_validation(
    settings: ValidationSettings, progress: Progress | None = None
) -> ValidationReport:
    """Run every pair to a decision or to `max_steps`, and sum up per bin."""
    rng = np.random.default_rng(settings.seed)
    theta1, theta2, bins = draw_pairs(settings, rng)
    policy = settings.decision
    per_step = settings.n if policy.allocation == Allocation.BLOCKS else 2 * settings.n
    truth = np.column_stack([theta1, theta2])
    if settings.opponents > 1:
        offsets = rng.uniform(
            -settings.spread, settings.spread, (truth.shape[0], settings.opponents)
        )
        truth = np.clip(truth[:, :, None] + offsets[:, None, :], 0.01, 0.99)
    runs = simulate(
        truth,
        policy,
        rng,
        per_step,
        settings.max_steps,
        progress=progress,
        unit=settings.games or 1,
        dispersion=settings.dispersion,
    )
    first_better = runs.board.better[:, 0, 1]
    decided = first_better | runs.board.better[:, 1, 0]
    equal = runs.board.equal[:, 0, 1] | runs.board.equal[:, 1, 0]
    code = np.where(
        ~decided, UNDECIDED, np.where(equal, EQUAL, np.where(first_better, GREATER, LESS))
    )
    truth_first = theta1 > theta2
    outcome = np.where(~decided, 0, np.where(first_better == truth_first, 1, -1)).astype(np.int8)
    steps = np.where(decided, runs.steps, 0)
    results = tuple(
        _bin_result(settings, i, bins, outcome, code, steps) for i in range(settings.bins)
    )
    return ValidationReport(settings, results, bins, steps, outcome)


def _bin_result(
    settings: ValidationSettings,
    i: int,
    bins: NDArray,
    outcome: NDArray,
    code: NDArray,
    steps: NDArray,
) -> BinResult:
    mine = bins == i
    pairs = int(mine.sum())
    decided = mine & (outcome != 0)
    low, high = round(i * BIN_WIDTH, 6), round((i + 1) * BIN_WIDTH, 6)
    return BinResult(
        low=low,
        high=high,
        label="equal" if i == 0 else f"{low:.2f}-{high:.2f}",
        pairs=pairs,
        correct=float(np.sum(mine & (outcome == 1)) / pairs),
        wrong=float(np.sum(mine & (outcome == -1)) / pairs),
        undecided=float(np.sum(mine & (outcome == 0)) / pairs),
        equal=float(np.sum(mine & (code == EQUAL)) / pairs),
        mean_steps=float(steps[decided].mean()) if decided.any() else None,
        max_steps=int(steps[decided].max()) if decided.any() else None,
    )


def format_table(report: ValidationReport) -> str:
    """The per-bin table printed by `cornerfarm validate`."""
    s = report.settings
    samples = f"games of {s.games} kicks" if s.games else "samples"
    cluster = (
        f", {s.opponents} opponents (offsets +-{s.spread:g}) in turn" if s.opponents > 1 else ""
    )
    dispersed = f", dispersion {s.dispersion:g}" if s.dispersion > 1.0 else ""
    unit = f" (unit {s.policy.unit})" if s.rule == "odds" else ""
    head = (
        f"System validation: rule {s.rule}{unit}, allocation {s.allocation}, n = {s.n} "
        f"{samples} per formation per step{cluster}{dispersed}, at most {s.max_steps} steps, "
        f"{s.pairs_per_bin} pairs per bin, seed {s.seed}"
    )
    cols = f"{'difference':>10}  {'pairs':>6}  {'correct':>7}  {'wrong':>6}  {'undecided':>9}"
    cols += f"  {'equal':>6}  {'mean steps':>10}  {'max steps':>9}"
    lines = [head, "", cols]
    for b in report.bins:
        mean = "-" if b.mean_steps is None else f"{b.mean_steps:.1f}"
        most = "-" if b.max_steps is None else str(b.max_steps)
        lines.append(
            f"{b.label:>10}  {b.pairs:>6}  {b.correct:>7.3f}  {b.wrong:>6.3f}  "
            f"{b.undecided:>9.3f}  {b.equal:>6.3f}  {mean:>10}  {most:>9}"
        )
    lines.append("")
    return "\n".join(lines)
