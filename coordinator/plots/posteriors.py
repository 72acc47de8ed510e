"""Posterior densities per cluster with their HDIs marked (the paper's Figures 4 and 5)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from cornerfarm.common.stats.beta import BetaPosterior
from cornerfarm.common.stats.policy import DEFAULT_PRIOR
from cornerfarm.coordinator.store import Store


def plot_posteriors(store: Store, out_dir: Path, mass: float = 0.95) -> list[Path]:
    """One PNG per cluster and one with every cluster side by side; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    prior = store.meta("prior")
    a0, b0 = DEFAULT_PRIOR if prior is None else json.loads(prior)
    posteriors = store.posteriors()
    clusters = store.clusters()
    best = {row.cluster: row.formation for row in store.association()}
    written = []
    fig_all, axes = plt.subplots(1, len(clusters), figsize=(5 * len(clusters), 3.6), squeeze=False)
    for ax_all, cluster in zip(axes[0], clusters, strict=True):
        fig, ax = plt.subplots(figsize=(6, 4))
        for target in (ax, ax_all):
            _draw_cluster(target, cluster, posteriors, a0, b0, mass, best.get(cluster))
        fig.tight_layout()
        path = out_dir / f"posterior-cluster-{cluster}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    fig_all.tight_layout()
    path = out_dir / "posteriors.png"
    fig_all.savefig(path, dpi=120)
    plt.close(fig_all)
    written.append(path)
    return written


def _draw_cluster(
    ax: plt.Axes,
    cluster: str,
    posteriors: dict,
    a0: float,
    b0: float,
    mass: float,
    best: str | None,
) -> None:
    arms = [(f, n, k) for (c, f), (_, n, k) in posteriors.items() if c == cluster]
    lows, highs = [], []
    for _, n, k in arms:
        lows.append(stats.beta.ppf(1e-4, a0 + k, b0 + n - k))
        highs.append(stats.beta.ppf(1 - 1e-4, a0 + k, b0 + n - k))
    x = np.linspace(max(0.0, min(lows) - 0.02), min(1.0, max(highs) + 0.02), 800)
    for formation, n, k in arms:
        posterior = BetaPosterior.of((a0, b0), 0, n, k, mass)
        a, b = posterior.alpha, posterior.beta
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
