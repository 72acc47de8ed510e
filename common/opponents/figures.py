"""Pictures of the clustering: dendrogram, distance heat map, and the partition itself.

Figures are made with matplotlib's object API (no pyplot, no global backend), so these
work on a head-less farm and in threads; `cli/figures.py` writes them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from scipy.cluster.hierarchy import dendrogram, leaves_list

from cornerfarm.common.opponents.clustering import Clustering
from cornerfarm.common.opponents.clusters_file import UNITS
from cornerfarm.common.opponents.partition import (
    GOAL_AREA_HALF_WIDTH,
    GOAL_AREA_X,
    PENALTY_AREA_HALF_WIDTH,
    PENALTY_AREA_X,
    PITCH_HALF_LENGTH,
    PITCH_HALF_WIDTH,
    Partition,
)

CORNER_BALL = (PITCH_HALF_LENGTH - 1.0, -(PITCH_HALF_WIDTH - 1.0))
"""Where the referee puts the ball for a corner kick in the canonical frame."""


def dendrogram_figure(clustering: Clustering) -> Figure:
    """The merge tree with the threshold drawn across it; leaves coloured by cluster."""
    cs = clustering.clusters
    fig = Figure(figsize=(max(6.0, 0.35 * len(clustering.names) + 2), 4.5))
    ax = fig.subplots()
    if clustering.linkage is None:
        ax.text(0.5, 0.5, f"one team: {clustering.names[0]}", ha="center", va="center")
        ax.set_axis_off()
    else:
        dendrogram(
            clustering.linkage,
            labels=list(clustering.names),
            color_threshold=cs.threshold,
            above_threshold_color="0.6",
            leaf_rotation=90,
            ax=ax,
        )
        ax.axhline(cs.threshold, color="crimson", linestyle="--", linewidth=1)
        ax.text(
            ax.get_xlim()[1],
            cs.threshold,
            f" threshold {cs.threshold:g} m",
            color="crimson",
            va="bottom",
            ha="right",
        )
        ax.set_ylabel(f"{cs.method} linkage distance ({UNITS[cs.distance]})")
    ax.set_title(f"{len(clustering.names)} teams, {len(cs.clusters)} clusters")
    return fig


def heatmap_figure(clustering: Clustering) -> Figure:
    """The distance matrix, teams in dendrogram order, cluster borders outlined."""
    order = (
        leaves_list(clustering.linkage).tolist()
        if clustering.linkage is not None
        else list(range(len(clustering.names)))
    )
    names = [clustering.names[i] for i in order]
    matrix = clustering.matrix[np.ix_(order, order)]
    size = max(5.0, 0.3 * len(names) + 3)
    fig = Figure(figsize=(size + 1, size))
    ax = fig.subplots()
    image = ax.imshow(matrix, cmap="viridis_r")
    fig.colorbar(image, ax=ax, label=UNITS[clustering.clusters.distance])
    if len(names) <= 60:
        ax.set_xticks(range(len(names)), names, rotation=90, fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
    cluster_of = {t: c.name for c in clustering.clusters.clusters for t in c.team_names}
    start = 0
    for k in range(1, len(names) + 1):
        if k == len(names) or cluster_of[names[k]] != cluster_of[names[start]]:
            ax.add_patch(
                Rectangle(
                    (start - 0.5, start - 0.5),
                    k - start,
                    k - start,
                    fill=False,
                    edgecolor="white",
                    linewidth=1.5,
                )
            )
            start = k
    ax.set_title("distance between teams' defending distributions")
    return fig


def partition_figure(
    partition: Partition,
    distribution: Sequence[float] | None = None,
    title: str | None = None,
) -> Figure:
    """The blocks over the attacking half, with their names (and counts when given)."""
    fig = Figure(figsize=(8.0, 7.2))
    ax = fig.subplots()
    _draw_half_pitch(ax)
    for index, block in enumerate(partition.blocks):
        ax.add_patch(
            Rectangle(
                (block.x0, block.y0),
                block.x1 - block.x0,
                block.y1 - block.y0,
                facecolor="tab:blue",
                alpha=0.12,
                edgecolor="tab:blue",
                linewidth=1.2,
            )
        )
        cx, cy = block.centre
        label = block.name
        if distribution is not None:
            label += f"\n{distribution[index]:.2f}"
        ax.text(cx, cy, label, ha="center", va="center", fontsize=9, color="navy")
    rx, ry = partition.rest_centre
    rest_label = "rest centre"
    if distribution is not None:
        rest_label += f"\n{distribution[-1]:.2f}"
    ax.plot([rx], [ry], marker="x", color="crimson", markersize=9)
    ax.text(rx, ry - 1.5, rest_label, ha="center", va="bottom", color="crimson", fontsize=9)
    ax.add_patch(Circle(CORNER_BALL, 0.8, color="black"))
    ax.annotate(
        "corner kick",
        CORNER_BALL,
        (CORNER_BALL[0] - 12, CORNER_BALL[1] + 2),
        arrowprops={"arrowstyle": "->"},
        fontsize=9,
    )
    ax.set_xlim(-2, PITCH_HALF_LENGTH + 3)
    ax.set_ylim(PITCH_HALF_WIDTH + 2, -PITCH_HALF_WIDTH - 2)  # y grows downwards, as on screen
    ax.set_aspect("equal")
    ax.set_xlabel("x (m): the attacker plays towards +x")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{partition.size} blocks: {len(partition.blocks)} rectangles + rest")
    return fig


def _draw_half_pitch(ax: Axes) -> None:
    line = {"fill": False, "edgecolor": "0.35", "linewidth": 1.0}
    hl, hw = PITCH_HALF_LENGTH, PITCH_HALF_WIDTH
    ax.add_patch(Rectangle((0, -hw), hl, 2 * hw, **line))
    ax.add_patch(
        Rectangle(
            (PENALTY_AREA_X, -PENALTY_AREA_HALF_WIDTH),
            hl - PENALTY_AREA_X,
            2 * PENALTY_AREA_HALF_WIDTH,
            **line,
        )
    )
    ax.add_patch(
        Rectangle(
            (GOAL_AREA_X, -GOAL_AREA_HALF_WIDTH),
            hl - GOAL_AREA_X,
            2 * GOAL_AREA_HALF_WIDTH,
            **line,
        )
    )
    ax.add_patch(Rectangle((hl, -7.01), 1.5, 14.02, **line))
    ax.add_patch(Circle((0, 0), 9.15, **line))
