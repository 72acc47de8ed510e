"""Pictures of the Learner: posterior densities per cluster with their HDIs marked (the
paper's Figures 4 and 5), and the system validation's figure (rates per bin, then steps
to a decision).

matplotlib's object API (no pyplot, no global backend); `cli/figures.py` writes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from scipy import stats

from cornerfarm.common.stats.beta import BetaPosterior
from cornerfarm.common.stats.validation import ValidationReport


def posterior_figures(
    clusters: Sequence[str],
    posteriors: Mapping[tuple[str, str], BetaPosterior],
    best: Mapping[str, str],
) -> dict[str, Figure]:
    """File stem -> figure: one per cluster (`posterior-cluster-NAME`) and one with every
    cluster side by side (`posteriors`); `best` marks each finished cluster's formation."""
    figures: dict[str, Figure] = {}
    together = Figure(figsize=(5 * len(clusters), 3.6))
    axes = together.subplots(1, len(clusters), squeeze=False)
    for shared, cluster in zip(axes[0], clusters, strict=True):
        alone = Figure(figsize=(6, 4))
        arms = [(f, p) for (c, f), p in posteriors.items() if c == cluster]
        for ax in (alone.subplots(), shared):
            _draw_cluster(ax, cluster, arms, best.get(cluster))
        figures[f"posterior-cluster-{cluster}"] = alone
    figures["posteriors"] = together
    return figures


def _draw_cluster(
    ax: Axes, cluster: str, arms: Sequence[tuple[str, BetaPosterior]], best: str | None
) -> None:
    lows = [stats.beta.ppf(1e-4, p.a, p.b) for _, p in arms]
    highs = [stats.beta.ppf(1 - 1e-4, p.a, p.b) for _, p in arms]
    x = np.linspace(max(0.0, min(lows) - 0.02), min(1.0, max(highs) + 0.02), 800)
    for formation, posterior in arms:
        a, b = posterior.a, posterior.b
        density = stats.beta.pdf(x, a, b)
        label = f"{formation}: Beta({a:g}, {b:g})" + ("  best" if formation == best else "")
        (line,) = ax.plot(x, density, lw=2 if formation == best else 1.3, label=label)
        lo, hi = posterior.hdi
        inside = (x >= lo) & (x <= hi)
        ax.fill_between(x[inside], density[inside], alpha=0.15, color=line.get_color())
    ax.set_title(f"cluster {cluster}")
    ax.set_xlabel("probability of a successful corner kick")
    ax.set_ylabel("posterior density")
    ax.legend(fontsize=8)


def validation_figure(report: ValidationReport) -> Figure:
    """Three panels: ordered rates per bin; steps of correctly, then wrongly ordered pairs."""
    bins = report.bins
    labels = [b.label for b in bins]
    x = np.arange(len(bins))
    fig = Figure(figsize=(9, 10))
    axes = fig.subplots(3, 1, sharex=True)
    s = report.settings
    fig.suptitle(
        f"System validation: {s.rule} rule, {s.allocation}, n = {s.n} per step, "
        f"{s.pairs_per_bin} pairs per bin"
    )
    correct = np.array([b.correct for b in bins])
    wrong = np.array([b.wrong for b in bins])
    undecided = np.array([b.undecided for b in bins])
    ax = axes[0]
    ax.bar(x[1:], correct[1:], color="tab:blue", label="correctly ordered")
    ax.bar(x[:1], correct[:1], color="black", label="correctly ordered (equal bin)")
    ax.bar(x, wrong, bottom=correct, color="tab:red", label="wrongly ordered")
    ax.bar(x, undecided, bottom=correct + wrong, color="lightgrey", label="undecided")
    ax.set_ylabel("rate of pairs")
    ax.set_ylim(0, 1)
    ax.legend(loc="lower right", fontsize="small")
    for ax, outcome, title in ((axes[1], 1, "correctly"), (axes[2], -1, "wrongly")):
        data = [
            report.pair_steps[(report.pair_bin == i) & (report.pair_outcome == outcome)]
            for i in range(len(bins))
        ]
        counts = [d.size for d in data]
        shown = [d if d.size else np.array([np.nan]) for d in data]
        ax.boxplot(shown, positions=x, widths=0.6, showfliers=True)
        for xi, c in zip(x, counts, strict=True):
            ax.annotate(
                str(c),
                (xi, 1.0),
                xycoords=("data", "axes fraction"),
                ha="center",
                va="bottom",
                fontsize="x-small",
            )
        ax.set_ylabel(f"steps, pairs {title} ordered")
        ax.set_ylim(0, s.max_steps + 1)
    axes[2].set_xticks(x, labels, rotation=45, ha="right")
    axes[2].set_xlabel("difference of true success rates (first bin: equal)")
    return fig
