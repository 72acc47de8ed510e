"""Figures to files: the one place a picture is written (PNG, its directory made)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cornerfarm.coordinator.store import Store

DPI = 120


def save(figure: Figure, path: Path) -> Path:
    """Lay `figure` out and write it to `path` (a PNG, rendered by Agg)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=DPI)
    return path


def save_all(figures: Mapping[str, Figure], directory: Path) -> list[Path]:
    """Each figure to `directory/STEM.png`; the paths written, in order."""
    return [save(figure, directory / f"{stem}.png") for stem, figure in figures.items()]


def posterior_plots(store: Store, directory: Path) -> list[Path]:
    """The posterior figures of a campaign database (`common/stats/figures.py`)."""
    from cornerfarm.common.stats.figures import posterior_figures

    best = {row.cluster: row.formation for row in store.association()}
    figures = posterior_figures(store.teams.clusters(), store.beta_posteriors(), best)
    return save_all(figures, directory)
