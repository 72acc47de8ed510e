"""The association table (cluster -> formation) and the per-team check, as data and text.

Built from the store alone, so `cornerfarm table --db` works on a finished campaign, on
one still running, and on a copy of its database. Formats: text, csv, json, markdown.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from typing import Any

from cornerfarm.coordinator.store import Store

FORMATS = ("text", "csv", "json", "markdown")
COLUMNS = ("cluster", "formation", "mean", "hdi_lo", "hdi_hi", "ratio", "games", "status", "reason")
PER_TEAM_COLUMNS = (
    "team",
    "cluster",
    "selected",
    "selected_mean",
    "selected_hdi_lo",
    "selected_hdi_hi",
    "best",
    "best_mean",
    "best_hdi_lo",
    "best_hdi_hi",
    "ratio",
    "games",
)


def _prior(store: Store) -> tuple[float, float]:
    raw = store.meta("prior")
    return tuple(json.loads(raw)) if raw else (2.0, 2.0)  # type: ignore[return-value]


def association_table(store: Store, mass: float = 0.95) -> dict[str, Any]:
    """Rows for every cluster: its association when finished, its leader while running."""
    from cornerfarm.common.stats.beta import beta_hdi  # scipy: only when a table is built

    finished = {row.cluster: row for row in store.association()}
    a, b = _prior(store)
    posteriors = store.posteriors()
    rows: list[dict[str, Any]] = []
    for cluster in store.clusters():
        if cluster in finished:
            r = finished[cluster]
            rows.append(
                {
                    "cluster": cluster,
                    "formation": r.formation,
                    "mean": r.mean,
                    "hdi_lo": r.hdi[0],
                    "hdi_hi": r.hdi[1],
                    "ratio": r.ratio,
                    "games": r.games,
                    "status": "finished",
                    "reason": r.reason,
                }
            )
            continue
        arms = [(f, g, n, k) for (c, f), (g, n, k) in posteriors.items() if c == cluster]
        means = sorted(((a + k) / (a + b + n), f, g, n, k) for f, g, n, k in arms)[::-1]
        mean, formation, _, n, k = means[0]
        lo, hi = beta_hdi(a + k, b + n - k, mass)
        ratio = mean / means[1][0] if len(means) > 1 and means[1][0] > 0 else None
        rows.append(
            {
                "cluster": cluster,
                "formation": formation,
                "mean": mean,
                "hdi_lo": lo,
                "hdi_hi": hi,
                "ratio": ratio,
                "games": sum(x[2] for x in means),
                "status": "running",
                "reason": "current leader",
            }
        )
    return {
        "campaign": store.meta("campaign"),
        "rows": rows,
        "flagged": [
            {"cluster": c, "formation": f, "opponent": o, "reason": r}
            for c, f, o, r in store.flagged()
        ],
    }


def per_team_table(store: Store, mass: float = 0.95) -> dict[str, Any]:
    """Teams whose own best formation differs from their cluster's (the paper's Table 2).

    Per-team posteriors come straight from the ledger (every game names its opponent).
    """
    from cornerfarm.common.stats.beta import beta_hdi  # scipy: only when a table is built

    a, b = _prior(store)
    selected = {row["cluster"]: row["formation"] for row in association_table(store, mass)["rows"]}
    sums = store.per_team_sums()
    rows: list[dict[str, Any]] = []
    for team, cluster in store.opponents():
        arms = {f: (g, n, k) for (c, o, f), (g, n, k) in sums.items() if o == team and c == cluster}
        if not arms or cluster not in selected:
            continue

        def mean(f: str, arms: dict[str, tuple[int, int, int]] = arms) -> float:
            _, n, k = arms.get(f, (0, 0, 0))
            return (a + k) / (a + b + n)

        best = max(arms, key=mean)
        chosen = selected[cluster]
        if best == chosen:
            continue
        _, n1, k1 = arms.get(chosen, (0, 0, 0))
        _, n2, k2 = arms[best]
        lo1, hi1 = beta_hdi(a + k1, b + n1 - k1, mass)
        lo2, hi2 = beta_hdi(a + k2, b + n2 - k2, mass)
        rows.append(
            {
                "team": team,
                "cluster": cluster,
                "selected": chosen,
                "selected_mean": mean(chosen),
                "selected_hdi_lo": lo1,
                "selected_hdi_hi": hi1,
                "best": best,
                "best_mean": mean(best),
                "best_hdi_lo": lo2,
                "best_hdi_hi": hi2,
                "ratio": mean(best) / mean(chosen),
                "games": sum(g for g, _, _ in arms.values()),
            }
        )
    return {"campaign": store.meta("campaign"), "rows": rows}


def render(table: dict[str, Any], fmt: str, columns: Sequence[str] = COLUMNS) -> str:
    """The table in one of FORMATS."""
    rows = table["rows"]
    if fmt == "json":
        return json.dumps(table, indent=2)
    if fmt == "csv":
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        return out.getvalue()
    cells = [[_cell(row.get(c)) for c in columns] for row in rows]
    if fmt == "markdown":
        lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(r) + " |" for r in cells]
        return "\n".join(lines) + "\n"
    widths = [
        max(len(c), *(len(r[i]) for r in cells)) if cells else len(c) for i, c in enumerate(columns)
    ]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    if not cells:
        lines.append("(no rows)")
    return "\n".join(lines) + "\n"


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)
