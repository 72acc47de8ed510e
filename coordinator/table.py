"""The association table (cluster -> formation) and the per-team check, as data and text.

Built from the store alone, so `cornerfarm table --db` works on a finished campaign, on
one still running, and on a copy of its database. Formats: text, csv, json, markdown.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from cornerfarm.common.errors import InvalidInputError, StoreError
from cornerfarm.common.situations import Situation, pairing_cluster, split_key
from cornerfarm.coordinator.store import Store

if TYPE_CHECKING:
    from cornerfarm.common.stats.beta import BetaPosterior
    from cornerfarm.common.stats.odd_workers import OddWorker
    from cornerfarm.common.stats.pooling import TeamEstimate

FORMATS = ("text", "csv", "json", "markdown")
COLUMNS = (
    "cluster",
    "formation",
    "mean",
    "hdi_lo",
    "hdi_hi",
    "ratio",
    "games",
    "later_games",
    "status",
    "reason",
)
"""`games` is what the row's numbers stand on (for a finished cluster: the games it was
decided on); `later_games` the games folded after the decision (late and per-team
validation games), counted apart."""
SITUATION_COLUMNS = ("situation", *COLUMNS)
"""A campaign of set plays other than corners: each row says which."""
STRATEGY_COLUMNS = (
    "team",
    "situation",
    "cluster",
    "formation",
    "mean",
    "hdi_lo",
    "hdi_hi",
    "games",
    "team_games",
    "status",
)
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
    "selected_pooled",
    "best_pooled",
    "pooled_choice",
)


def association_table(
    store: Store, mass: float = 0.95, odd: Sequence[OddWorker] | None = None
) -> dict[str, Any]:
    """Rows for every cluster: its association when finished, its leader while running;
    and beside them the pins results are held to, the workers whose results were
    excluded, and the workers the odd-worker check flags (`odd`: the coordinator's
    flags; None: checked on the database now)."""
    finished = {row.cluster: row for row in store.association()}
    validating = validation_left(store)
    posteriors = store.beta_posteriors(mass=mass)
    folded = {c: 0 for c in store.teams.clusters()}
    for (c, _), p in posteriors.items():
        folded[c] = folded.get(c, 0) + p.games
    rows: list[dict[str, Any]] = []
    for cluster in store.teams.clusters():
        situation, name = split_key(cluster)
        if cluster in finished:
            r = finished[cluster]
            rows.append(
                {
                    "situation": situation.value,
                    "cluster": name,
                    "formation": r.formation,
                    "mean": r.mean,
                    "hdi_lo": r.hdi[0],
                    "hdi_hi": r.hdi[1],
                    "ratio": r.ratio,
                    "games": r.games,
                    "later_games": folded.get(cluster, 0) - r.games,
                    "status": "validating" if validating.get(cluster) else "finished",
                    "reason": r.reason,
                }
            )
            continue
        arms = {f: posterior for (c, f), posterior in posteriors.items() if c == cluster}
        games = sum(p.games for p in arms.values())
        if games == 0:  # no evidence: no leader (the prior would pick one by name)
            rows.append(
                {
                    "situation": situation.value,
                    "cluster": name,
                    "formation": None,
                    "mean": None,
                    "hdi_lo": None,
                    "hdi_hi": None,
                    "ratio": None,
                    "games": 0,
                    "later_games": 0,
                    "status": "running",
                    "reason": "no games yet",
                }
            )
            continue
        order = sorted(arms, key=lambda f: (arms[f].mean, f), reverse=True)
        leader = arms[order[0]]
        second = arms[order[1]].mean if len(order) > 1 else 0.0
        rows.append(
            {
                "situation": situation.value,
                "cluster": name,
                "formation": order[0],
                "mean": leader.mean,
                "hdi_lo": leader.hdi[0],
                "hdi_hi": leader.hdi[1],
                "ratio": leader.mean / second if second > 0 else None,
                "games": sum(p.games for p in arms.values()),
                "later_games": 0,
                "status": "running",
                "reason": "current leader",
            }
        )
    return {
        "campaign": store.meta("campaign"),
        "situations": list(dict.fromkeys(r["situation"] for r in rows)),
        "rows": rows,
        "flagged": [
            {"cluster": c, "formation": f, "opponent": o, "reason": r}
            for c, f, o, r in store.flagged()
        ],
        "odd_workers": [flag.to_json() for flag in (_odd(store) if odd is None else odd)],
        "excluded_workers": store.excluded_workers(),
        "pins": {item: {"value": v, "from": src} for item, (v, src) in store.pins.get().items()},
    }


def validation_left(store: Store) -> dict[str, int]:
    """Cluster -> per-team validation games still to fold (campaigns with `per_team`):
    a decided cluster is finished once they are, as the coordinator counts it. Pairings
    flagged (their games fail) owe none."""
    body = json.loads(store.meta("fingerprint_body") or "{}")
    wanted = int(body.get("per_team.min_games") or 0) if body.get("per_team") else 0
    if not wanted:
        return {}
    sums = store.per_team_sums()
    flagged = {(c, f, o) for c, f, o, _ in store.flagged()}
    formations = store.teams.formations_by_cluster()
    left: dict[str, int] = {}
    for opponent, cluster in store.teams.opponents():
        for formation in formations.get(cluster, []):
            if (cluster, formation, opponent) in flagged:
                continue
            games = sums.get((cluster, opponent, formation), (0, 0, 0))[0]
            left[cluster] = left.get(cluster, 0) + max(0, wanted - games)
    return left


def per_team_table(store: Store, mass: float = 0.95) -> dict[str, Any]:
    """Teams whose own best formation differs from their cluster's (the paper's Table 2),
    with the pooled estimates beside the raw ones.

    Per-team posteriors come straight from the ledger (every game names its opponent);
    the pooled ones are `common/stats/pooling.py`'s (the pooling strength in `kappa`).
    A team is listed when its own best, or its pooled choice, is not its cluster's.
    """
    selected = {
        pairing_cluster(row["situation"], row["cluster"]): row["formation"]
        for row in association_table(store, mass)["rows"]
    }
    posteriors = store.team_posteriors(mass)
    pooling = {s: pooled_estimates(store, s) for s in store.teams.situations()}
    rows: list[dict[str, Any]] = []
    for team, cluster in store.teams.opponents():
        arms = {f: p for (c, o, f), p in posteriors.items() if o == team and c == cluster}
        if not arms or cluster not in selected:
            continue
        best = max(arms, key=lambda f, arms=arms: arms[f].mean)
        chosen = selected[cluster]
        pooled = pooling[split_key(cluster)[0]][1]
        mine_pooled = {f: e.mean for (t, f), e in pooled.items() if t == team}
        choice = min(mine_pooled, key=lambda f: (-mine_pooled[f], f))
        if best == chosen and choice == chosen:
            continue
        mine = arms.get(chosen) or _no_games(store, mass)
        theirs = arms[best]
        rows.append(
            {
                "team": team,
                "cluster": cluster,
                "selected": chosen,
                "selected_mean": mine.mean,
                "selected_hdi_lo": mine.hdi[0],
                "selected_hdi_hi": mine.hdi[1],
                "best": best,
                "best_mean": theirs.mean,
                "best_hdi_lo": theirs.hdi[0],
                "best_hdi_hi": theirs.hdi[1],
                "ratio": theirs.mean / mine.mean,
                "games": sum(p.games for p in arms.values()),
                "selected_pooled": mine_pooled.get(chosen),
                "best_pooled": mine_pooled.get(best),
                "pooled_choice": choice,
            }
        )
    kappa = next(iter(pooling.values()))[0] if pooling else None
    kappas = {str(s): k for s, (k, _) in pooling.items()}
    return {"campaign": store.meta("campaign"), "kappa": kappa, "kappas": kappas, "rows": rows}


def pooled_estimates(
    store: Store, situation: Situation = Situation.CORNER_KICK
) -> tuple[float | None, dict[tuple[str, str], TeamEstimate]]:
    """Each played team's own games in `situation` pooled with its cluster's there
    (`pooling.pool`): the pooling strength kappa (None when no team has games of its
    own) and every (team, formation) estimate. What `table --per-team` and the Selector
    both read."""
    from cornerfarm.common.stats.pooling import pool  # scipy only when a table is built

    clusters = {t: c for t, c in store.teams.opponents() if split_key(c)[0] == situation}
    team_counts = {
        (o, f): (n, k) for (c, o, f), (_, n, k) in store.per_team_sums().items()
        if clusters.get(o) == c
    }  # fmt: skip
    played = {t: c for t, c in clusters.items() if any(o == t for o, _ in team_counts)}
    if not played:
        return None, {}
    cluster_counts = {key: (n, k) for key, (_, n, k) in store.posteriors().items()}
    try:
        return pool(store.prior(), played, cluster_counts, team_counts)
    except InvalidInputError as exc:
        raise StoreError(f"{store.path}: the ledger and the posteriors disagree: {exc}") from exc


def _odd(store: Store) -> list[OddWorker]:
    from cornerfarm.coordinator.oddwatch import check  # scipy only when a table is built

    return check(store)


def _no_games(store: Store, mass: float) -> BetaPosterior:
    from cornerfarm.common.stats.beta import BetaPosterior  # scipy only when a table is built

    return BetaPosterior.of(store.prior(), 0, 0, 0, mass)


def columns_of(table: dict[str, Any]) -> Sequence[str]:
    """An association table's columns: with the situation when it holds set plays other
    than corner kicks."""
    corners = [Situation.CORNER_KICK.value]
    return COLUMNS if table.get("situations", corners) in (corners, []) else SITUATION_COLUMNS


def render(table: dict[str, Any], fmt: str, columns: Sequence[str] | None = None) -> str:
    """The table in one of FORMATS (columns: the association table's, `columns_of`)."""
    rows = table["rows"]
    columns = columns_of(table) if columns is None else columns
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


def is_rendered(text: str) -> bool:
    """Whether `text` is a table that `render` wrote, in any format and either column set,
    so that an output path is replaced only when it holds one."""
    first = text.split("\n", 1)[0]
    for columns in (COLUMNS, SITUATION_COLUMNS, PER_TEAM_COLUMNS, STRATEGY_COLUMNS):
        markdown = "| " + " | ".join(columns) + " |"
        if first in (",".join(columns), markdown) or first.split() == list(columns):
            return True
    try:
        table = json.loads(text)
    except (ValueError, RecursionError):
        return False
    return isinstance(table, dict) and "campaign" in table and isinstance(table.get("rows"), list)


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)
