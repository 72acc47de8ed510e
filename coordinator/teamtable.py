"""The campaign's formations and opponents as the database keeps them (the store holds
one TeamTable): names in the campaign's order, each entry's spec, and every team of the
clusters file with the defence it stored, for the Selector.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from cornerfarm.common.errors import StoreError
from cornerfarm.common.situations import Situation, pairing_cluster, split_key
from cornerfarm.coordinator.schema import OpponentRow


class TeamTable:
    """The formations and opponents tables, read."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn = conn
        self.path = path

    def formation_specs(self) -> dict[str, dict[str, Any]]:
        """formation -> its campaign entry."""
        rows = self.conn.execute("SELECT name, spec FROM formations ORDER BY position")
        return {
            name: parsed(self.path, spec, f"formations[{name!r}].spec", dict) or {}
            for name, spec in rows
        }

    def opponent_rows(self) -> list[OpponentRow]:
        """Every team of the campaign, played or not, by name."""
        rows = self.conn.execute(
            "SELECT name, cluster, played, distribution, corners, positions FROM opponents"
            " ORDER BY name"
        )
        return [self._opponent(*row) for row in rows]

    def _opponent(
        self, name: str, cluster: str, played: int, distribution: str | None,
        corners: int | None, positions: str | None,
    ) -> OpponentRow:  # fmt: skip
        where = f"opponents[{name!r}]"
        values = None
        if distribution is not None:
            values = tuple(float(v) for v in parsed(self.path, distribution, where, list))
        points: tuple[tuple[float, float], ...] = ()
        error = 0.0
        if positions is not None:
            data = parsed(self.path, positions, f"{where}.positions", dict)
            try:
                points = tuple((float(x), float(y)) for x, y in data["points"])
                error = float(data["error"])
            except (KeyError, TypeError, ValueError) as exc:
                raise StoreError(
                    f"{self.path}: {where}.positions: expected points and error"
                ) from exc
        return OpponentRow(name, cluster, bool(played), values, corners, points, error)

    def formations(self) -> list[str]:
        return [
            name for (name,) in self.conn.execute("SELECT name FROM formations ORDER BY position")
        ]

    def formations_by_cluster(self) -> dict[str, list[str]]:
        """Cluster key -> the formations that compete there (its posteriors' rows)."""
        out: dict[str, list[str]] = {}
        for cluster, formation in self.conn.execute("SELECT cluster, formation FROM posteriors"):
            out.setdefault(cluster, []).append(formation)
        return out

    def opponents(self) -> list[tuple[str, str]]:
        """(opponent, cluster key) of every pairing cluster a played opponent sits in:
        one per situation (`common/situations.py`)."""
        return list(self.conn.execute("SELECT opponent, cluster FROM pairings ORDER BY seq"))

    def situation_members(self, situation: Situation) -> list[OpponentRow]:
        """The clusters file's teams of a set play other than corners, with their cluster
        keys there and their defences (played or not)."""
        played = {name for name, _ in self.opponents()}
        rows = self.conn.execute(
            "SELECT name, cluster, corners, positions FROM situation_members"
            " WHERE situation = ? ORDER BY name",
            (str(situation),),
        )
        return [
            self._opponent(
                name, pairing_cluster(situation, cluster), name in played, None, corners, positions
            )
            for name, cluster, corners, positions in rows
        ]

    def situations(self) -> list[Situation]:
        """The set plays the campaign studies, in its order (corner kicks for a database
        that names no pairing)."""
        return list(dict.fromkeys(split_key(c)[0] for c in self.clusters())) or [
            Situation.CORNER_KICK
        ]

    def clusters(self) -> list[str]:
        """The cluster keys, situation by situation, in the campaign's order."""
        return list(dict.fromkeys(cluster for _, cluster in self.opponents()))


def parsed(path: Path, text: str, where: str, kind: type) -> Any:
    """A JSON column's value, or StoreError naming the database and the column."""
    try:
        value = json.loads(text)
    except (TypeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{path}: {where} is not valid JSON: {exc}") from exc
    if not isinstance(value, kind):
        raise StoreError(f"{path}: {where}: expected a JSON {kind.__name__}")
    return value
