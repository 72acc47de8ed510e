"""The odd-worker check on the campaign database: each pairing's games read from the
store, flagged by `common/stats/odd_workers.py`.

The engine holds one OddWatch and refreshes it once a second for the clusters with new
folds; `cornerfarm table --json` reads the same check from a database.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field

from cornerfarm.common.campaign.model import OddWorkerSettings
from cornerfarm.common.stats.odd_workers import Game, OddWorker, Pairing, flagged
from cornerfarm.coordinator.store import Store

log = logging.getLogger("cornerfarm.coordinator.engine")

META = "odd_workers"
"""Meta key of the campaign's odd-worker settings (JSON), for readers of the database."""


def games_of(store: Store, clusters: Iterable[str]) -> dict[Pairing, list[Game]]:
    """Each pairing's games in issue order (`Store.pairing_games`)."""
    out: dict[Pairing, list[Game]] = {}
    for cluster in clusters:
        for formation, opponent, worker, n, k in store.pairing_games(cluster):
            out.setdefault(Pairing(cluster, formation, opponent), []).append((worker, n, k))
    return out


def settings_of(store: Store) -> OddWorkerSettings:
    """The settings the coordinator last ran with (the defaults before any)."""
    raw = store.meta(META)
    if raw is None:
        return OddWorkerSettings()
    body = json.loads(raw)
    return OddWorkerSettings(alpha=float(body["alpha"]), workers=int(body["workers"]))


def pairings_of(store: Store) -> int:
    """How many pairings the campaign has (what the check's union bound counts)."""
    return max(1, len(store.teams.formations()) * len(store.teams.opponents()))


def check(store: Store) -> list[OddWorker]:
    """The workers flagged now on the database's games (what `table --json` shows)."""
    settings = settings_of(store)
    return flagged(
        games_of(store, store.teams.clusters()),
        settings.alpha,
        settings.workers,
        pairings_of(store),
    )


@dataclass
class OddWatch:
    """The coordinator's odd-worker flags, kept for the progress topics."""

    settings: OddWorkerSettings
    pairings: int
    dirty: set[str] = field(default_factory=set)
    games: dict[str, dict[Pairing, list[Game]]] = field(default_factory=dict)
    flags: list[OddWorker] = field(default_factory=list)
    told: set[tuple[str, Pairing]] = field(default_factory=set)

    def note_fold(self, cluster: str) -> None:
        self.dirty.add(cluster)

    def refresh(self, store: Store) -> list[OddWorker]:
        """Read the clusters with new folds again and flag; the flags raised anew."""
        if not self.dirty:
            return []
        for cluster in sorted(self.dirty):
            self.games[cluster] = games_of(store, [cluster])
        self.dirty.clear()
        everything = {p: g for by_pairing in self.games.values() for p, g in by_pairing.items()}
        self.flags = flagged(everything, self.settings.alpha, self.settings.workers, self.pairings)
        new = [f for f in self.flags if (f.worker, f.pairing) not in self.told]
        for flag in new:
            self.told.add((flag.worker, flag.pairing))
            log.warning(
                "coordinator: odd %s; its results stay folded: `cornerfarm exclude-worker %s "
                "--db DB` takes them out",
                flag.line(),
                flag.worker,
            )
        return new

    def of_worker(self, worker: str) -> list[OddWorker]:
        return [f for f in self.flags if f.worker == worker]
