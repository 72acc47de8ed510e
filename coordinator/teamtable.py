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

    def opponents(self) -> list[tuple[str, str]]:
        return list(
            self.conn.execute(
                "SELECT name, cluster FROM opponents WHERE played = 1 ORDER BY position"
            )
        )

    def clusters(self) -> list[str]:
        rows = self.conn.execute(
            "SELECT cluster, MIN(position) p FROM opponents WHERE played = 1"
            " GROUP BY cluster ORDER BY p"
        )
        return [r[0] for r in rows]


def parsed(path: Path, text: str, where: str, kind: type) -> Any:
    """A JSON column's value, or StoreError naming the database and the column."""
    try:
        value = json.loads(text)
    except (TypeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{path}: {where} is not valid JSON: {exc}") from exc
    if not isinstance(value, kind):
        raise StoreError(f"{path}: {where}: expected a JSON {kind.__name__}")
    return value
