"""The live terminal view of a farm's progress topics (rich), shared by monitor and demo."""

from __future__ import annotations

from typing import Any

from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from cornerfarm.common.situations import PLURALS, SITUATIONS, split_key

STATUS_STYLE = {"best": "bold green", "active": "yellow", "retired": "dim"}


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    seconds = int(seconds)
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


SILENT_AFTER_S = 2.0
"""The coordinator publishes every second: a summary older than this is news missed."""


def render(
    summary: dict[str, Any] | None,
    clusters: dict[str, dict[str, Any]],
    workers: dict[str, dict[str, Any]],
    size: tuple[int, int] | None = None,
    silent_s: float | None = None,
) -> Group:
    """Summary line, one table per cluster, and the workers.

    `size` (columns, lines of the terminal): what does not fit is folded, the workers
    table first (into one line), then each cluster (into one line). `silent_s`: how long
    since the last summary arrived; past SILENT_AFTER_S the view says so, and that what
    it shows is what the coordinator last reported."""
    columns, lines = size or (10_000, 10_000)
    summary_lines = 1 + 230 // max(columns, 40)
    cluster_lines = sum(len(c.get("formations", [])) + 4 for c in clusters.values())
    worker_lines = len(workers) + 4 if workers else 0
    fold_workers = summary_lines + cluster_lines + worker_lines > lines
    fold_clusters = summary_lines + cluster_lines + (1 if workers else 0) > lines
    parts: list[Any] = []
    if summary is None:
        parts.append(Text("waiting for the coordinator's progress...", style="dim"))
    else:
        state = "finished" if summary.get("finished") else "running"
        silent = silent_s is not None and silent_s > SILENT_AFTER_S and state == "running"
        eta = summary.get("eta_s")
        eta_text = _duration(eta) if eta is not None else "- (too little evidence)"
        parts.append(
            Text.assemble(
                (f"campaign {summary.get('campaign')} ", "bold"),
                (
                    f"{state} (as last reported)" if silent else state,
                    "yellow" if silent else "green",
                ),
                f"  games {summary.get('games_done')} done, {summary.get('running')} running, "
                f"{summary.get('queued')} queued  |  clusters {summary.get('clusters_decided', 0)}/"
                f"{summary.get('clusters')} decided  |  workers {summary.get('workers')} "
                f"({summary.get('slots')} slots)  |  {summary.get('games_per_hour')} games/h  |  "
                f"ETA {eta_text} "
                f"(budget {_duration(summary.get('eta_budget_s'))})"
                f"  |  rejected {summary.get('rejected')}, re-issued {summary.get('reissued')}",
            )
        )
        if silent:
            parts.append(
                Text(f"coordinator silent for {silent_s:.0f} s: stopped, or cut off?", "bold red")
            )
        odd = summary.get("odd_workers") or []
        if odd:
            parts.append(Text(f"odd workers: {', '.join(odd)} (see the workers table)", "red"))
    ordered = sorted(clusters, key=situation_order)
    several = len({split_key(name)[0] for name in ordered}) > 1
    situation = None
    for name in ordered:
        if several and split_key(name)[0] != situation:
            situation = split_key(name)[0]
            parts.append(Text(PLURALS[situation], style="bold underline"))
        parts.append(
            _cluster_line(clusters[name]) if fold_clusters else _cluster_table(clusters[name])
        )
    if workers and fold_workers:
        parts.append(_workers_line(workers))
    elif workers:
        table = Table(title="workers", title_justify="left", expand=False)
        for column in ("worker", "alive", "state", "slots", "running", "done", "seen", "check"):
            table.add_column(column)
        for name in sorted(workers):
            w = workers[name]
            table.add_row(  # Text, not markup: names come from the bus
                *map(
                    Text,
                    (
                        name,
                        "yes" if w.get("alive") else "no",
                        str(w.get("state") or "-"),
                        str(w.get("slots")),
                        ", ".join(w.get("running", [])) or "-",
                        str(w.get("done")),
                        f"{w.get('last_seen_s')} s ago"
                        if w.get("last_seen_s") is not None
                        else "-",
                    ),
                ),
                _check(w),
            )
        parts.append(table)
    return Group(*parts)


def _check(worker: dict[str, Any]) -> Text:
    """What the coordinator's checks say of a worker: refused, odd on a pairing, or ok."""
    if worker.get("refused"):
        return Text(f"refused: {worker['refused']}", style="red")
    odd = worker.get("odd") or []
    if odd:
        return Text(
            "; ".join(
                f"odd on {o['cluster']}/{o['formation']}/{o['opponent']}: {o['rate']:.3f} vs "
                f"{o['others_rate']:.3f} over {o['games']} games"
                for o in odd
            ),
            style="red",
        )
    return Text("ok", style="dim")


def _workers_line(workers: dict[str, dict[str, Any]]) -> Text:
    states: dict[str, int] = {}
    for w in workers.values():
        state = str(w.get("state") or "unknown") if w.get("alive") else "gone"
        states[state] = states.get(state, 0) + 1
    slots = sum(int(w.get("slots") or 0) for w in workers.values() if w.get("alive"))
    running = sum(len(w.get("running", [])) for w in workers.values())
    detail = ", ".join(f"{n} {state}" for state, n in sorted(states.items()))
    odd = sum(1 for w in workers.values() if w.get("odd") or w.get("refused"))
    flagged = f", {odd} odd or refused" if odd else ""
    return Text(
        f"workers: {len(workers)} ({detail}), {slots} slots, {running} games running{flagged}",
        style="red" if odd else "dim",
    )


def situation_order(key: str) -> tuple[int, str]:
    """Clusters grouped by set play (in `Situation` order), by name within each."""
    situation, name = split_key(key)
    return (SITUATIONS.index(situation), name)


def _title(cluster: dict[str, Any]) -> str:
    return f"cluster {split_key(str(cluster.get('cluster')))[1]}"


def _cluster_line(cluster: dict[str, Any]) -> Text:
    association = cluster.get("association")
    formations = cluster.get("formations", [])
    games = sum(int(f.get("games") or 0) for f in formations)
    if association:
        state = (
            f"{association['formation']} ({association['reason']}, {association['games']} games)"
        )
    elif games:
        lead = max(formations, key=lambda f: f.get("mean", 0))
        state = f"running, {games} games, leader {lead['formation']} {lead.get('mean', 0):.3f}"
    else:
        state = "no games yet"
    return Text(f"{_title(cluster)}: {state}")


def _cluster_table(cluster: dict[str, Any]) -> Panel:
    table = Table(expand=False, box=None)
    for column in ("formation", "status", "games", "corners", "successes", "mean", "95% HDI"):
        table.add_column(column, justify="right" if column != "formation" else "left")
    for f in cluster.get("formations", []):
        style = STATUS_STYLE.get(f.get("status", ""), "")
        lo, hi = f.get("hdi", [0.0, 0.0])
        table.add_row(
            Text(f["formation"]),
            Text(f.get("status", ""), style=style),
            *map(Text, (str(f.get("games")), str(f.get("n")), str(f.get("k")))),
            f"{f.get('mean', 0):.3f}",
            f"[{lo:.3f}, {hi:.3f}]",
        )
    decided = (
        "; ".join(
            f"{d['better']} {'>' if d['verdict'] == 'greater' else '~'} {d['worse']}"
            for d in cluster.get("decided", [])
        )
        or "none yet"
    )
    association = cluster.get("association")
    title = _title(cluster)
    if association:
        # The games it was decided on: rows may show more (games in flight then, and
        # validation games), so the header says when, not how many now.
        title += (
            f": {association['formation']} "
            f"({association['reason']} after {association['games']} games)"
        )
    return Panel(
        Group(table, Text(f"decided: {decided}", style="dim")),
        title=Text(title),
        title_align="left",
        expand=False,
    )
