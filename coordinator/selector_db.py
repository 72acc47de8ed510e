"""The Selector's data: the campaign database read (read-only), a log or a bus query
turned into an observed defence, and the answer from the pure core (`selector.py`).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornerfarm.common.errors import (
    ConfigError,
    InvalidInputError,
    LogFormatError,
    SelectionError,
    StoreError,
)
from cornerfarm.common.messages import SelectQuery
from cornerfarm.common.opponents.distance import LEGACY_DISTANCE, Distance, TeamMetric
from cornerfarm.common.opponents.distributions import (
    DefendedCorner,
    TeamDistribution,
    collect,
    team_from_corners,
)
from cornerfarm.common.opponents.partition import Partition, default_partition
from cornerfarm.common.opponents.positions import SUPPORT_POINTS
from cornerfarm.common.stats.pooling import TeamEstimate, pool
from cornerfarm.coordinator.selector import Association, Member, Selection, place


@dataclass(frozen=True)
class SelectorData:
    """What the Selector needs from the campaign database."""

    members: tuple[Member, ...]
    associations: tuple[Association, ...]
    formations: Mapping[str, Mapping[str, Any]]
    partition: Partition
    threshold: float | None = None
    """meta 'threshold', when the campaign stored the clustering threshold."""
    distance: Distance = LEGACY_DISTANCE
    """meta 'distance': how the clusters file placed teams."""
    estimates: Mapping[tuple[str, str], TeamEstimate] = field(default_factory=dict)
    """Known teams' pooled estimates (`pooling.pool`)."""
    pooling_strength: float | None = None

    @property
    def support(self) -> int | None:
        """Points a new team's positions are compressed to: the members' own."""
        sizes = {len(m.positions) for m in self.members if m.positions}
        return sizes.pop() if len(sizes) == 1 else None

    @property
    def metric(self) -> TeamMetric:
        return TeamMetric(self.distance, self.partition)


def read_db(db_path: str | Path) -> SelectorData:
    """Read the tables the Selector uses, with SQLite opened read-only, in one read
    transaction: a coordinator folding meanwhile commits either before or after it,
    so the posteriors and the ledger always agree."""
    path = Path(db_path)
    if not path.is_file():
        raise StoreError(f"{path}: no such campaign database")
    try:
        connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise StoreError(f"{path}: cannot open the campaign database: {exc}") from exc
    try:
        connection.execute("BEGIN")  # one snapshot of every table (WAL)
        return _read_tables(connection, path)
    except sqlite3.Error as exc:
        raise StoreError(f"{path}: not a campaign database the Selector can read: {exc}") from exc
    finally:
        connection.close()


def _read_tables(connection: sqlite3.Connection, path: Path) -> SelectorData:
    formations: dict[str, Mapping[str, Any]] = {}
    for name, spec in connection.execute("SELECT name, spec FROM formations"):
        formations[name] = _json_value(spec, path, f"formations[{name!r}].spec", dict) or {}
    columns = {row[1] for row in connection.execute("PRAGMA table_info(opponents)")}
    stored = "positions" if "positions" in columns else "NULL"
    members = tuple(
        _member(path, name, cluster, dist, corners, points)
        for name, cluster, dist, corners, points in connection.execute(
            f"SELECT name, cluster, distribution, corners, {stored} FROM opponents ORDER BY name"
        )
    )
    associations = tuple(
        Association(*row)
        for row in connection.execute(
            "SELECT cluster, formation, mean, hdi_lo, hdi_hi, ratio, games, "
            "COALESCE(status, ''), COALESCE(reason, '') FROM association ORDER BY cluster"
        )
    )
    partition = default_partition()
    row = connection.execute("SELECT value FROM meta WHERE key = 'partition'").fetchone()
    if row is not None and row[0]:
        data = _json_value(row[0], path, "meta['partition']", dict)
        try:
            partition = Partition.from_dict(data, f"{path}: meta['partition']")
        except ConfigError as exc:
            raise StoreError(f"{path}: the stored partition is not valid: {exc}") from exc
    threshold = None
    row = connection.execute("SELECT value FROM meta WHERE key = 'threshold'").fetchone()
    if row is not None and row[0] is not None:
        try:
            threshold = float(row[0])
        except ValueError as exc:
            raise StoreError(f"{path}: meta['threshold'] is not a number: {row[0]!r}") from exc
    distance = LEGACY_DISTANCE
    row = connection.execute("SELECT value FROM meta WHERE key = 'distance'").fetchone()
    if row is not None and row[0]:
        try:
            distance = Distance(row[0])
        except ValueError as exc:
            raise StoreError(f"{path}: meta['distance'] is unknown: {row[0]!r}") from exc
    kappa, estimates = _pooled_estimates(connection, path, members)
    return SelectorData(
        members, associations, formations, partition, threshold, distance, estimates, kappa
    )


def _pooled_estimates(
    connection: sqlite3.Connection, path: Path, members: Sequence[Member]
) -> tuple[float | None, dict[tuple[str, str], TeamEstimate]]:
    """The played teams' games pooled with their clusters' (none without a ledger)."""
    tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master")}
    if not {"ledger", "posteriors"} <= tables:
        return None, {}
    row = connection.execute("SELECT value FROM meta WHERE key = 'prior'").fetchone()
    prior = tuple(_json_value(row[0], path, "meta['prior']", list)) if row else (2.0, 2.0)
    clusters = {m.name: m.cluster for m in members}
    cluster_counts = {
        (c, f): (int(n), int(k))
        for c, f, n, k in connection.execute("SELECT cluster, formation, n, k FROM posteriors")
    }
    team_counts = {
        (o, f): (int(n), int(k))
        for c, o, f, n, k in connection.execute(
            "SELECT cluster, opponent, formation, SUM(n), SUM(k) FROM ledger"
            " GROUP BY cluster, opponent, formation"
        )
        if clusters.get(o) == c
    }
    played = {t: c for t, c in clusters.items() if any(o == t for o, _ in team_counts)}
    if not played:
        return None, {}
    try:
        return pool((float(prior[0]), float(prior[1])), played, cluster_counts, team_counts)
    except InvalidInputError as exc:
        raise StoreError(f"{path}: the ledger and the posteriors disagree: {exc}") from exc


def _member(
    path: Path,
    name: str,
    cluster: str,
    distribution: str | None,
    corners: int | None,
    positions: str | None,
) -> Member:
    where = f"opponents[{name!r}]"
    values = None
    if distribution is not None:
        values = tuple(float(v) for v in _json_value(distribution, path, where, list))
    points: tuple[tuple[float, float], ...] = ()
    error = 0.0
    if positions is not None:
        data = _json_value(positions, path, f"{where}.positions", dict)
        try:
            points = tuple((float(x), float(y)) for x, y in data["points"])
            error = float(data["error"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StoreError(f"{path}: {where}.positions: expected points and error") from exc
    return Member(name, cluster, values, corners, points, error)


def _json_value(text: str, path: Path, where: str, kind: type) -> Any:
    try:
        value = json.loads(text)
    except (TypeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{path}: {where} is not valid JSON: {exc}") from exc
    if not isinstance(value, kind):
        raise StoreError(f"{path}: {where}: expected a JSON {kind.__name__}")
    return value


def select(
    db_path: str | Path,
    team: str | None = None,
    log: str | Path | None = None,
    *,
    us: str | None = None,
) -> Selection:
    """The formation to use against `team`, or against the opponent playing in `log`.

    With a log and no team, the opponent is the log's one team with defended corner
    kicks that is not `us`. Raises SelectionError when the opponent cannot be placed.
    """
    data = read_db(db_path)
    known = {m.name for m in data.members}
    if team is not None and (log is None or team in known):
        return _place_known(team, data)
    if log is None:
        raise SelectionError("name the opponent (team) or give a game log it played (log)")
    collection = collect([log], data.partition, data.support)
    if collection.problems:
        raise LogFormatError(collection.problems[0].message)
    observed = {t.name: t for t in collection.teams}
    everyone = sorted([*observed, *(u.name for u in collection.unplaced)])
    if team is None:
        theirs = [name for name in observed if name != us]
        if len(theirs) != 1:
            found = ", ".join(theirs) or "none"
            raise SelectionError(
                f"{log}: cannot tell the opponent: teams defending corner kicks other than "
                f"ours: {found}; name it with --team (or ours with --us)"
            )
        team = theirs[0]
        if team in known:
            return _place_known(team, data)
    if team not in observed:
        reason = (
            "defends no corner kick in it"
            if team in everyone
            else f"does not play in it (teams: {', '.join(everyone) or 'none'})"
        )
        raise SelectionError(f"{log}: team {team!r} {reason}, so it cannot be placed")
    return place(
        team,
        observed[team],
        data.members,
        data.associations,
        data.formations,
        data.metric,
        data.threshold,
    )


def _place_known(team: str, data: SelectorData) -> Selection:
    return place(
        team,
        None,
        data.members,
        data.associations,
        data.formations,
        data.metric,
        estimates=data.estimates,
    )


def select_query(db_path: str | Path, query: SelectQuery) -> Selection:
    """The bus Selector: a team by name, else placed by the defence the query carries
    (its defenders' positions at one or more corners, or its block distribution)."""
    data = read_db(db_path)
    if query.team in {m.name for m in data.members} or not (query.corners or query.distribution):
        return _place_known(query.team, data)
    return place(
        query.team,
        observed_defence(query, data),
        data.members,
        data.associations,
        data.formations,
        data.metric,
        data.threshold,
    )


def observed_defence(query: SelectQuery, data: SelectorData) -> TeamDistribution:
    """What a query says of its team's defence, as the campaign's distance needs it."""
    if query.corners:
        corners = [
            DefendedCorner("query", 0, query.team, "", tuple(c), tuple(range(1, len(c) + 1)))
            for c in query.corners
        ]
        return team_from_corners(
            query.team, corners, data.partition, data.support or SUPPORT_POINTS
        )
    if data.distance is Distance.POSITIONS:
        raise SelectionError(
            f"team {query.team!r}: the campaign places teams by their defenders' positions; "
            "send the positions of its corners ('corners'), not a distribution"
        )
    if len(query.distribution) != data.partition.size:
        raise SelectionError(
            f"team {query.team!r}: distribution has {len(query.distribution)} entries, the "
            f"partition has {data.partition.size} blocks"
        )
    return TeamDistribution(query.team, 1, tuple(query.distribution))
