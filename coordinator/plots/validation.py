"""The validation figure, after the paper's: rates per bin, then steps to a decision."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from cornerfarm.common.stats.validation import ValidationReport


def plot_validation(report: ValidationReport, path: str | Path) -> None:
    """Three panels: ordered rates per bin; steps of correctly, then wrongly ordered pairs."""
    bins = report.bins
    labels = [b.label for b in bins]
    x = np.arange(len(bins))
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), sharex=True)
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
