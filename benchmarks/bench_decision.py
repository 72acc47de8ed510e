"""Decision-engine benchmark: HDI speed, and samples to a decision against the lower bound.

Prints, in one run:
1. the time of one difference HDI: exact (scalar and vectorised) against the normal
   fast path;
2. for each case of true success rates (one sample = one corner kick), the mean number
   of samples until the best formation is identified and the error rate, for the paper's
   rule with blocks (n = 20 samples per formation per step), GLR (proven threshold) with
   blocks and with Top-Two Thompson sampling, and GLR (heuristic threshold) with Top-Two,
   each as a ratio to the lower bound T*(mu) * kl(delta, 1 - delta) of Garivier &
   Kaufmann (2016).

GLR runs are checked after batches of about 1/200 of the samples so far (at least one
sample per formation), which is how a farm with many games in flight behaves.
3. in games of 37 corner kicks, as a campaign pays: on the paper's cases and on success
   rates measured in real rcssserver campaigns with helios-base teams, for the paper's
   rule (blocks of 10 games; and Top-Two), GLR with the proven threshold and with the
   heuristic one (blocks of 10 games; Top-Two two games at a time, as a farm folds while
   the next games run), and the odds rule (proven; blocks, Top-Two and balanced, which
   it pairs best): mean and 95th-percentile games to the association, the error rate
   with its 95% (Wilson) interval, and the corner kicks as a ratio to the bound;
4. the frontier: error rate against mean games, for the paper's rule at several HDI
   masses and GLR (proven, heuristic) at several deltas, with Top-Two, and the odds rule
   at several deltas, balanced; then each setting's games over the three real-rate
   clusters beside the paper's blocks of 10, with its wrong associations there.
5. the summary the targets are judged on: each proven rule's worst ratio to the bound
   and worst upper end of the error's interval over the cases, and games over the three
   real-rate clusters against the paper's blocks of 10;
6. the proven odds rule (balanced) as delta falls, 0.05, 0.01 and 0.001, on every case:
   its ratio to the bound at that delta and its error, with enough runs per cell
   (at least 4 / delta) that the upper end of the error's interval can fall below delta.
7. clusters as a farm plays them (`bench_clusters.py`): several opponents per cluster met
   in turn, and overdispersed games, for each rule (the odds rule counting kicks and
   counting games), its error, decided ties and games.

    python benchmarks/bench_decision.py [--runs 200] [--seed 1] [--games-only]
        [--plot OUT.png] [--clusters OUT.md]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_clusters
from scipy import optimize

from cornerfarm.common.stats.compare import bernoulli_kl, paper_codes
from cornerfarm.common.stats.difference import diff_hdi, diff_hdi_many, normal_diff_hdi
from cornerfarm.common.stats.policy import DecisionPolicy
from cornerfarm.common.stats.simulate import simulate

CASES = {
    ".22/.20/.12": (0.22, 0.20, 0.12),
    ".25/.20": (0.25, 0.20),
    ".23/.20": (0.23, 0.20),
    ".30/.26/.22/.18/.14": (0.30, 0.26, 0.22, 0.18, 0.14),
}
METHODS = (
    ("paper", "blocks", {}),
    ("glr", "blocks", {"threshold": "proven"}),
    ("glr", "top-two", {"threshold": "proven"}),
    ("glr", "top-two", {"threshold": "heuristic"}),
)
REAL_CASES = {
    "zonal F1/F2/F3": (0.048, 0.005, 0.086),
    "man-marking F1/F2/F3": (0.235, 0.011, 0.095),
    "high-line F1/F2/F3": (0.444, 0.027, 0.319),
}
"""Goal or shot on target per corner kick, 370 kicks per formation and cluster, measured in
real rcssserver campaigns with helios-base teams."""
GAME_KICKS = 37
GAME_METHODS = (
    ("paper", "blocks", {}),
    ("paper", "top-two", {}),
    ("glr", "blocks", {"threshold": "proven"}),
    ("glr", "top-two", {"threshold": "proven"}),
    ("glr", "top-two", {"threshold": "heuristic"}),
    ("odds", "blocks", {}),
    ("odds", "top-two", {}),
    ("odds", "balanced", {}),
)
BLOCK_GAMES = 10
IN_FLIGHT = 2
"""Top-Two and balanced: games allocated per step (folded together), as on a farm of two
slots."""
MAX_GAME_KICKS = 2_000_000
PAPER_BLOCK = 20
GLR_GROWTH = 200
"""GLR runs look at their counts after batches of 1/200 of the samples so far."""
MAX_SAMPLES = 2_000_000
"""Per run; a run that reaches it counts as undecided (none did in the recorded runs)."""
MAX_STEPS = 10**9
"""No step budget: runs end at a decision or at MAX_SAMPLES."""


def characteristic_time(mu: tuple[float, ...]) -> float:
    """T*(mu) for best-arm identification with Bernoulli arms (the best arm is unique)."""
    mu_arr = np.asarray(mu, dtype=float)
    best = int(np.argmax(mu_arr))
    others = [a for a in range(mu_arr.size) if a != best]

    def costs(w: np.ndarray) -> np.ndarray:
        out = []
        for a in others:
            m = (w[best] * mu_arr[best] + w[a] * mu_arr[a]) / (w[best] + w[a])
            out.append(w[best] * bernoulli_kl(mu_arr[best], m) + w[a] * bernoulli_kl(mu_arr[a], m))
        return np.array(out, dtype=float)

    k = mu_arr.size
    x0 = np.append(np.full(k, 1.0 / k), 0.0)
    cons = [
        {"type": "eq", "fun": lambda x: np.sum(x[:k]) - 1.0},
        {"type": "ineq", "fun": lambda x: costs(np.maximum(x[:k], 1e-12)) - x[k]},
    ]
    res = optimize.minimize(
        lambda x: -x[k],
        x0,
        method="SLSQP",
        constraints=cons,
        bounds=[(1e-9, 1.0)] * k + [(0.0, None)],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return 1.0 / float(min(costs(np.maximum(res.x[:k], 1e-12))))


def race(
    mu: tuple[float, ...],
    rule: str,
    allocation: str,
    extra: dict,
    runs: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Samples used and the formation identified as best, for `runs` independent runs,
    decided by the planner's own step (`simulate` over `judge.decide`)."""
    policy = DecisionPolicy(rule=rule, allocation=allocation, max_games=10**9, **extra)
    truth = np.broadcast_to(np.asarray(mu, dtype=float), (runs, len(mu)))
    if rule == "paper":
        result = simulate(truth, policy, rng, PAPER_BLOCK, MAX_STEPS, max_samples=MAX_SAMPLES)
    else:
        result = simulate(
            truth, policy, rng, 1, MAX_STEPS, growth=GLR_GROWTH, max_samples=MAX_SAMPLES
        )
    return result.n.sum(axis=1), result.chosen


def games_race(
    mu: tuple[float, ...], policy: DecisionPolicy, runs: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Games played and the formation chosen, `runs` runs in games of 37 corner kicks."""
    truth = np.broadcast_to(np.asarray(mu, dtype=float), (runs, len(mu)))
    per_step = BLOCK_GAMES if policy.allocation == "blocks" else IN_FLIGHT
    result = simulate(
        truth, policy, rng, per_step, MAX_STEPS, max_samples=MAX_GAME_KICKS, unit=GAME_KICKS
    )
    return result.n.sum(axis=1) // GAME_KICKS, result.chosen


def wilson(errors: int, runs: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of an error rate of `errors` in `runs`."""
    p = errors / runs
    centre = (p + z * z / (2 * runs)) / (1 + z * z / runs)
    half = z * np.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs)) / (1 + z * z / runs)
    return max(0.0, centre - half), min(1.0, centre + half)


def label(rule: str, allocation: str, extra: dict) -> str:
    threshold = f" {extra['threshold']}" if "threshold" in extra else ""
    return f"{rule}{threshold} + {allocation}"


Row = tuple[str, str, float, float, float, float]
"""(case, method, mean games, upper end of the error's 95% interval, kicks / bound, error
rate)."""


def games_table(runs: int, rng: np.random.Generator) -> list[Row]:
    delta = DecisionPolicy().delta
    kl = float(bernoulli_kl(delta, 1.0 - delta))
    print(
        f"Games of {GAME_KICKS} corner kicks to the association, {runs} runs per cell "
        f"(blocks: {BLOCK_GAMES} games per formation per round; top-two: {IN_FLIGHT} games "
        f"per step); delta = {delta}, mass 0.95"
    )
    print(
        f"  {'case':<22}{'method':<26}{'mean':>7}{'p95':>7}{'error':>8}{'95% CI':>16}"
        f"{'kicks/bound':>12}"
    )
    rows: list[Row] = []
    for name, mu in {**CASES, **REAL_CASES}.items():
        bound = characteristic_time(mu) * kl
        best = int(np.argmax(mu))
        for rule, allocation, extra in GAME_METHODS:
            policy = DecisionPolicy(rule=rule, allocation=allocation, max_games=10**9, **extra)
            games, chosen = games_race(mu, policy, runs, rng)
            errors = int(np.sum(chosen != best))
            lo, hi = wilson(errors, runs)
            print(
                f"  {name:<22}{label(rule, allocation, extra):<26}{games.mean():>7.0f}"
                f"{np.quantile(games, 0.95):>7.0f}{errors / runs:>8.1%}"
                f"{f'[{lo:.1%}, {hi:.1%}]':>16}{games.mean() * GAME_KICKS / bound:>12.2f}",
                flush=True,
            )
            method = label(rule, allocation, extra)
            ratio = float(games.mean()) * GAME_KICKS / bound
            rows.append((name, method, float(games.mean()), hi, ratio, errors / runs))
        print()
    return rows


def summary(rows: list[Row]) -> None:
    """Each method over every case: what the targets are judged on, side by side."""
    paper = sum(r[2] for r in rows if r[0] in REAL_CASES and r[1] == "paper + blocks")
    print(
        f"Summary over the {len(CASES) + len(REAL_CASES)} cases: worst kicks/bound, worst "
        f"upper end of the error's 95% interval, games over the {len(REAL_CASES)} real-rate "
        f"clusters (paper + blocks: {paper:.0f})"
    )
    for method in dict.fromkeys(r[1] for r in rows):
        mine = [r for r in rows if r[1] == method]
        real = sum(r[2] for r in mine if r[0] in REAL_CASES)
        print(
            f"  {method:<26} worst {max(r[4] for r in mine):5.2f}x bound, errors <= "
            f"{max(r[3] for r in mine):5.1%}, {real:5.0f} games ({real / paper - 1:+.0%})"
        )
    print()


FRONTIER = (
    [("paper", "top-two", {"mass": m}) for m in (0.9, 0.95, 0.99)]
    + [("glr", "top-two", {"threshold": "proven", "delta": d}) for d in (0.01, 0.05, 0.2)]
    + [("glr", "top-two", {"threshold": "heuristic", "delta": d}) for d in (0.01, 0.05, 0.2)]
    + [("odds", "balanced", {"delta": d}) for d in (0.01, 0.05, 0.2)]
)


Point = tuple[str, str, float, float]
"""(case, setting, mean games, error rate)."""


def frontier(runs: int, rng: np.random.Generator) -> list[Point]:
    print(
        f"Frontier: error rate against mean games (Top-Two for paper and GLR, balanced for "
        f"odds; {IN_FLIGHT} games per step)"
    )
    points: list[Point] = []
    for name, mu in {**REAL_CASES, ".25/.20": CASES[".25/.20"]}.items():
        best = int(np.argmax(mu))
        print(f"  {name}")
        for rule, allocation, extra in FRONTIER:
            policy = DecisionPolicy(rule=rule, allocation=allocation, max_games=10**9, **extra)
            games, chosen = games_race(mu, policy, runs, rng)
            setting = f"{rule} " + ", ".join(f"{k} {v}" for k, v in extra.items())
            error = float(np.mean(chosen != best))
            points.append((name, setting, float(games.mean()), error))
            print(f"    {setting}: {games.mean():.0f} games, {error:.1%} wrong", flush=True)
    print()
    return points


def frontier_totals(rows: list[Row], points: list[Point], runs: int) -> None:
    """Games over the three real-rate clusters for each frontier setting, beside the paper's
    blocks of 10, with the wrong associations over those clusters' runs: the games target
    is judged at equal or lower error."""
    paper = [r for r in rows if r[0] in REAL_CASES and r[1] == "paper + blocks"]
    base = sum(r[2] for r in paper)
    base_wrong = round(sum(r[5] for r in paper) * runs)
    total = len(REAL_CASES) * runs
    print(
        f"Frontier over the {len(REAL_CASES)} real-rate clusters: games in all, and wrong "
        f"associations in {total} runs (paper + blocks: {base:.0f} games, {base_wrong} wrong)"
    )
    for setting in dict.fromkeys(p[1] for p in points):
        mine = [p for p in points if p[1] == setting and p[0] in REAL_CASES]
        games = sum(p[2] for p in mine)
        wrong = round(sum(p[3] for p in mine) * runs)
        print(f"  {setting:<34}{games:>6.0f} games ({games / base - 1:+.0%}), {wrong} wrong")
    print()


def plot_frontier(points: list[Point], out: Path) -> None:
    """Error rate against mean games, one panel per case, one marker per rule family."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(p[0] for p in points))
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 3.8), squeeze=False)
    styles = {
        "paper": ("o", "tab:blue"),
        "proven": ("s", "tab:green"),
        "heuristic": ("^", "tab:red"),
        "odds": ("D", "tab:purple"),
    }
    for ax, case in zip(axes[0], cases, strict=True):
        for _, setting, games, error in (p for p in points if p[0] == case):
            family = next(f for f in ("odds", "proven", "heuristic", "paper") if f in setting)
            marker, colour = styles[family]
            ax.scatter(games, 100 * error, marker=marker, color=colour)
            ax.annotate(
                setting.split(" ")[-1],
                (games, 100 * error),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
        ax.set_xscale("log")
        worst = max(100 * p[3] for p in points if p[0] == case)
        ax.set_ylim(-0.05 * max(worst, 1.0), 1.15 * max(worst, 1.0))
        ax.set_title(case, fontsize=10)
        ax.set_xlabel("mean games of 37 corner kicks")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("wrong association (%)")
    handles = [
        plt.Line2D([], [], marker=m, color=c, linestyle="", label=label)
        for label, (m, c) in (
            ("paper rule (HDI mass)", styles["paper"]),
            ("GLR proven (delta)", styles["proven"]),
            ("GLR heuristic (delta)", styles["heuristic"]),
            ("odds (delta)", styles["odds"]),
        )
    ]
    fig.legend(handles=handles, loc="upper center", ncol=4, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.savefig(out, dpi=110)
    print(f"frontier plot: {out}")


def time_hdi() -> None:
    rng = np.random.default_rng(0)
    size = 2000
    n = rng.integers(20, 5000, size)
    k1, k2 = rng.binomial(n, 0.22), rng.binomial(n, 0.20)
    a1, b1, a2, b2 = 2.0 + k1, 2.0 + n - k1, 2.0 + k2, 2.0 + n - k2
    started = time.perf_counter()
    for i in range(200):
        diff_hdi(a1[i], b1[i], a2[i], b2[i])
    scalar = (time.perf_counter() - started) / 200
    started = time.perf_counter()
    diff_hdi_many(a1, b1, a2, b2)
    many = (time.perf_counter() - started) / size
    started = time.perf_counter()
    for _ in range(20):
        normal_diff_hdi(a1, b1, a2, b2)
    fast = (time.perf_counter() - started) / (20 * size)
    policy = DecisionPolicy()
    started = time.perf_counter()
    paper_codes(a1, b1, a2, b2, policy.mass, policy.rope)
    verdicts = (time.perf_counter() - started) / size
    print("Difference HDI, per pair (posteriors after 20-5000 kicks at .22 vs .20)")
    print(f"  exact, one pair (diff_hdi)          {scalar * 1e3:8.3f} ms   1.0x")
    print(f"  exact, vectorised (diff_hdi_many)   {many * 1e3:8.3f} ms   {scalar / many:5.1f}x")
    print(
        f"  verdict, fast path + exact fallback {verdicts * 1e3:8.3f} ms   "
        f"{scalar / verdicts:5.1f}x"
    )
    print(f"  normal fast path alone              {fast * 1e3:8.4f} ms {scalar / fast:7.0f}x")
    print()


DELTAS = (0.05, 0.01, 0.001)
"""Part 6: the bound's kl(delta, 1 - delta) grows like log(1 / delta) while the odds rule's
threshold is log(U / delta) plus constants, so its ratio to the bound falls with delta."""


def delta_table(runs: int, rng: np.random.Generator) -> None:
    print(
        f"The odds rule (proven, balanced, {IN_FLIGHT} games per step) as delta falls: "
        f"kicks / bound at that delta, error with its 95% interval"
    )
    for delta in DELTAS:
        kl = float(bernoulli_kl(delta, 1.0 - delta))
        cell_runs = max(runs, int(np.ceil(4.0 / delta)))
        policy = DecisionPolicy(rule="odds", allocation="balanced", max_games=10**9, delta=delta)
        worst_ratio, worst_hi = 0.0, 0.0
        print(f"  delta {delta}, {cell_runs} runs per case")
        for name, mu in {**CASES, **REAL_CASES}.items():
            bound = characteristic_time(mu) * kl
            games, chosen = games_race(mu, policy, cell_runs, rng)
            errors = int(np.sum(chosen != int(np.argmax(mu))))
            lo, hi = wilson(errors, cell_runs)
            ratio = float(games.mean()) * GAME_KICKS / bound
            worst_ratio, worst_hi = max(worst_ratio, ratio), max(worst_hi, hi)
            print(
                f"    {name:<22}{games.mean():>7.0f} games{ratio:>7.2f}x bound"
                f"{errors / cell_runs:>9.2%}{f'[{lo:.2%}, {hi:.2%}]':>18}",
                flush=True,
            )
        print(
            f"    worst {worst_ratio:.2f}x bound, worst upper end {worst_hi:.2%} "
            f"({'<=' if worst_hi <= delta else '>'} delta {delta})"
        )
    print()


def samples_table(runs: int, rng: np.random.Generator) -> None:
    delta = DecisionPolicy().delta
    kl = float(bernoulli_kl(delta, 1.0 - delta))
    print(
        f"Samples to identify the best formation / lower bound T*(mu) kl(delta, 1-delta), "
        f"delta = {delta}, {runs} runs per cell (error rate in brackets)"
    )
    header = f"  {'case':<22}{'bound':>9}"
    for rule, allocation, extra in METHODS:
        header += f"  {label(rule, allocation, extra):>24}"
    print(header)
    for name, mu in CASES.items():
        bound = characteristic_time(mu) * kl
        row = f"  {name:<22}{bound:>9.0f}"
        for rule, allocation, extra in METHODS:
            samples, chosen = race(mu, rule, allocation, extra, runs, rng)
            error = float(np.mean(chosen != int(np.argmax(mu))))
            cell = f"{samples.mean() / bound:.2f} ({error:.1%})"
            row += f"  {cell:>24}"
        print(row, flush=True)
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--games-only", action="store_true", help="parts 3 to 6 only")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="the frontier as a figure")
    parser.add_argument(
        "--clusters", type=Path, metavar="OUT.md", help="part 7's tables as markdown, for docs"
    )
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    if not args.games_only:
        time_hdi()
        samples_table(args.runs, rng)
    rows = games_table(args.runs, rng)
    summary(rows)
    points = frontier(args.runs, rng)
    frontier_totals(rows, points, args.runs)
    if args.plot:
        plot_frontier(points, args.plot)
    delta_table(args.runs, rng)
    print("7. Clusters of several opponents and overdispersed games")
    cells = bench_clusters.run(max(args.runs, 1000), rng)
    text = bench_clusters.markdown(cells)
    print(text)
    if args.clusters:
        args.clusters.write_text(text)


if __name__ == "__main__":
    main()
