"""The paper's system validation (Section 5.3): can the engine order known success rates?

Pairs of true rates (theta1, theta2) are drawn so that their difference falls in
0.01-wide bins, `pairs_per_bin` pairs per bin; the first bin, [0, 0.01), stands for
"equal". Each step plays n Bernoulli samples (corner kicks) per formation (blocks), or
2n samples shared out by Top-Two Thompson sampling, folds them into the Beta posteriors,
and lets the decision rule judge every still-undecided pair. A pair is correctly ordered
when the formation the rule calls better (at "equal": the one with the smaller posterior
variance) has the higher true rate, wrongly ordered otherwise, undecided when no verdict
came within `max_steps` steps.

All pairs run at once as arrays, and every random draw comes from one generator seeded
with `seed`, so a run is reproducible bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.compare import EQUAL, GREATER, LESS, UNDECIDED, glr_codes, paper_codes
from cornerfarm.common.stats.policy import ALLOCATIONS, RULES, DecisionPolicy

BIN_WIDTH = 0.01
THETA_RANGE = (0.05, 0.6)
"""The lower true rate of a pair is uniform in this range (corner-kick success rates)."""

Progress = Callable[[int, int], None]
"""Called with (steps done, max_steps) after every step."""


@dataclass(frozen=True)
class ValidationSettings:
    n: int = 20
    """Samples (corner kicks) per formation per step."""
    max_steps: int = 50
    pairs_per_bin: int = 10
    bins: int = 10
    rule: str = "paper"
    allocation: str = "blocks"
    seed: int = 0
    policy: DecisionPolicy = field(default_factory=DecisionPolicy)
    """Prior, mass, ROPE, check order, HDI shortcut, delta and top-two beta come from here;
    its rule and allocation are replaced by the two fields above."""

    def __post_init__(self) -> None:
        for name in ("n", "max_steps", "pairs_per_bin", "bins"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        if self.rule not in RULES:
            raise InvalidInputError(f"rule must be one of {', '.join(RULES)}, got {self.rule!r}")
        if self.allocation not in ALLOCATIONS:
            raise InvalidInputError(
                f"allocation must be one of {', '.join(ALLOCATIONS)}, got {self.allocation!r}"
            )
        if THETA_RANGE[1] + self.bins * BIN_WIDTH > 1.0:
            top = round((1.0 - THETA_RANGE[1]) / BIN_WIDTH)
            raise InvalidInputError(
                f"bins must be at most {top}, so that every true rate stays below 1; "
                f"got {self.bins}"
            )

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
            "top_two_beta": p.top_two_beta,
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
    seconds: float
    pair_bin: NDArray[np.intp]
    """Per pair: its bin; with the two arrays below, what the plot draws."""
    pair_steps: NDArray[np.int64]
    """Per pair: steps to its decision (0 = undecided)."""
    pair_outcome: NDArray[np.int8]
    """Per pair: 1 correct, -1 wrong, 0 undecided."""

    def to_json(self) -> dict:
        return {
            "settings": self.settings.to_json(),
            "bins": [asdict(b) for b in self.bins],
            "seconds": round(self.seconds, 3),
        }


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
    started = time.perf_counter()
    rng = np.random.default_rng(settings.seed)
    theta1, theta2, bins = draw_pairs(settings, rng)
    count = bins.size
    n1 = np.zeros(count, dtype=np.int64)
    n2 = np.zeros(count, dtype=np.int64)
    k1 = np.zeros(count, dtype=np.int64)
    k2 = np.zeros(count, dtype=np.int64)
    code = np.full(count, UNDECIDED, dtype=np.int8)
    steps = np.zeros(count, dtype=np.int64)
    first_better = np.zeros(count, dtype=bool)
    prior_a, prior_b = settings.policy.prior
    for step in range(1, settings.max_steps + 1):
        open_ = np.flatnonzero(code == UNDECIDED)
        if open_.size == 0:
            if progress:
                progress(settings.max_steps, settings.max_steps)
            break
        play1, play2 = _allocate(settings, rng, open_, n1, k1, n2, k2)
        k1[open_] += rng.binomial(play1, theta1[open_])
        k2[open_] += rng.binomial(play2, theta2[open_])
        n1[open_] += play1
        n2[open_] += play2
        a1, b1 = prior_a + k1[open_], prior_b + n1[open_] - k1[open_]
        a2, b2 = prior_a + k2[open_], prior_b + n2[open_] - k2[open_]
        verdict = _judge(settings, a1, b1, a2, b2, n1[open_], k1[open_], n2[open_], k2[open_])
        hit = verdict != UNDECIDED
        idx = open_[hit]
        code[idx] = verdict[hit]
        steps[idx] = step
        first_better[idx] = _first_is_better(verdict[hit], a1[hit], b1[hit], a2[hit], b2[hit])
        if progress:
            progress(step, settings.max_steps)
    truth_first = theta1 > theta2
    outcome = np.where(code == UNDECIDED, 0, np.where(first_better == truth_first, 1, -1)).astype(
        np.int8
    )
    results = tuple(
        _bin_result(settings, i, bins, outcome, code, steps) for i in range(settings.bins)
    )
    return ValidationReport(settings, results, time.perf_counter() - started, bins, steps, outcome)


def _allocate(
    settings: ValidationSettings,
    rng: np.random.Generator,
    open_: NDArray[np.intp],
    n1: NDArray,
    k1: NDArray,
    n2: NDArray,
    k2: NDArray,
) -> tuple[NDArray, NDArray]:
    """Samples for formation 1 and 2 of each open pair in this step."""
    if settings.allocation == "blocks":
        full = np.full(open_.size, settings.n, dtype=np.int64)
        return full, full
    # Top-Two with two formations: the challenger is always the other one.
    pa, pb = settings.policy.prior
    draws = 2 * settings.n
    shape = (draws, open_.size)
    t1 = rng.beta(pa + k1[open_], pb + n1[open_] - k1[open_], size=shape)
    t2 = rng.beta(pa + k2[open_], pb + n2[open_] - k2[open_], size=shape)
    leader_is_1 = t1 > t2
    play_leader = rng.random(shape) < settings.policy.top_two_beta
    play1 = np.sum(leader_is_1 == play_leader, axis=0).astype(np.int64)
    return play1, draws - play1


def _judge(settings: ValidationSettings, a1, b1, a2, b2, n1, k1, n2, k2) -> NDArray[np.int8]:
    p = settings.policy
    if settings.rule == "glr":
        return glr_codes(n1, k1, n2, k2, n1 + n2, p.delta)
    return paper_codes(a1, b1, a2, b2, p.mass, p.rope, p.check_order, p.hdi_shortcut)


def _first_is_better(verdict: NDArray, a1, b1, a2, b2) -> NDArray[np.bool_]:
    """GREATER / LESS say it; at EQUAL the smaller variance wins (then the higher mean)."""
    s1, s2 = a1 + b1, a2 + b2
    var1 = a1 * b1 / (s1 * s1 * (s1 + 1.0))
    var2 = a2 * b2 / (s2 * s2 * (s2 + 1.0))
    by_variance = np.where(var1 != var2, var1 < var2, a1 / s1 >= a2 / s2)
    return np.where(verdict == GREATER, True, np.where(verdict == LESS, False, by_variance))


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
    head = (
        f"System validation: rule {s.rule}, allocation {s.allocation}, n = {s.n} samples per "
        f"formation per step, at most {s.max_steps} steps, {s.pairs_per_bin} pairs per bin, "
        f"seed {s.seed}"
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
    lines.append(f"{int(report.pair_bin.size)} pairs in {report.seconds:.1f} s")
    return "\n".join(lines)
