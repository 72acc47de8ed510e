"""A strategy per opponent: for each team, the formation of each set play, from the
association table of the cluster it sits in there, with its evidence.

The paper's next step (its Conclusion): a team sits in one cluster per situation, and
the formations chosen for those clusters make its strategy. Built from the store alone,
like the association table (`coordinator/table.py`).
"""

from __future__ import annotations

from typing import Any

from cornerfarm.common.situations import pairing_cluster, split_key
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.table import association_table


def strategy_table(store: Store, mass: float = 0.95, team: str | None = None) -> dict[str, Any]:
    """One row per (played team, situation): the formation its cluster there is
    associated with (or leads with, while running), the cluster's evidence (mean, HDI,
    games) and the team's own games in that situation. `team`: that team's rows only."""
    table = association_table(store, mass, odd=[])
    by_key = {pairing_cluster(r["situation"], r["cluster"]): r for r in table["rows"]}
    own: dict[tuple[str, str], int] = {}
    for (cluster, opponent, _), (games, _, _) in store.per_team_sums().items():
        own[(cluster, opponent)] = own.get((cluster, opponent), 0) + games
    rows: list[dict[str, Any]] = []
    for name, key in sorted(store.teams.opponents(), key=lambda p: p[0]):
        if team is not None and name != team:
            continue
        row = by_key[key]
        situation, cluster = split_key(key)
        rows.append(
            {
                "team": name,
                "situation": situation.value,
                "cluster": cluster,
                "formation": row["formation"],
                "mean": row["mean"],
                "hdi_lo": row["hdi_lo"],
                "hdi_hi": row["hdi_hi"],
                "games": row["games"],
                "team_games": own.get((key, name), 0),
                "status": row["status"],
            }
        )
    return {"campaign": table["campaign"], "situations": table["situations"], "rows": rows}
