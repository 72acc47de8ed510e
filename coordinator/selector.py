"""The Selector: which of our corner-kick formations to use against a given opponent.

A known opponent (one of the campaign's) gets its cluster's formation. An unknown one
is placed from a game log: its defence is computed as the clusters file's was (its
defenders' positions, or its distribution over the campaign's partition), and it joins
the cluster whose members are nearest on average (the mean distance, `distance.py`'s,
from it to each member with a stored defence). The answer carries how sure the learned
association is: the formation's posterior mean success rate, its HDI and the ratio to
the runner-up, as the Learner stored them.

`place` is the pure core (rows in, a frozen Selection out); `select` reads the campaign
database (read-only) and the log, and calls it. A coach process or the coordinator's
queryable can call either.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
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

FORMATION_PATH_KEYS = ("formation_dir", "formation_file")
"""Keys of a formation's spec that `--print formation-dir` prints (the first present)."""


class Placement(StrEnum):
    """How the opponent was put in its cluster."""

    KNOWN = "known team"
    NEAREST = "nearest cluster by mean distance to members"


class Evidence(StrEnum):
    """What decided a known team's formation."""

    CLUSTER = "its cluster's games"
    TEAM = "its own games, pooled with its cluster's"


@dataclass(frozen=True)
class Association:
    """One row of the `association` table: a cluster's learned formation."""

    cluster: str
    formation: str | None
    mean: float | None = None
    hdi_lo: float | None = None
    hdi_hi: float | None = None
    ratio: float | None = None
    games: int | None = None
    status: str = ""
    reason: str = ""


@dataclass(frozen=True)
class Member:
    """One row of the `opponents` table: a campaign opponent and its cluster."""

    name: str
    cluster: str
    distribution: tuple[float, ...] | None = None
    corners: int | None = None
    positions: tuple[tuple[float, float], ...] = ()
    position_error: float = 0.0

    @property
    def defence(self) -> TeamDistribution:
        return TeamDistribution(
            self.name,
            self.corners or 0,
            self.distribution or (),
            (),
            self.positions,
            self.position_error,
        )


@dataclass(frozen=True)
class Selection:
    """The Selector's answer for one opponent."""

    team: str
    cluster: str
    placed_by: Placement
    formation: str
    formation_spec_json: str
    """The campaign's entry for the formation, as JSON text (see `formation_spec`)."""
    distance: float | None = None
    """Mean distance (m per defender) to the cluster's members; None for a known team."""
    corners: int | None = None
    """Corner kicks the opponent's distribution came from (placement from a log)."""
    candidates: tuple[tuple[str, float], ...] = ()
    """Every cluster with its mean distance to the opponent, nearest first."""
    mean: float | None = None
    hdi: tuple[float, float] | None = None
    ratio: float | None = None
    games: int | None = None
    status: str = ""
    reason: str = ""
    threshold: float | None = None
    """The clustering threshold (m) when the campaign stored one: a placement farther than
    this joins a cluster the opponent would not have been merged into."""
    evidence: Evidence = Evidence.CLUSTER
    pooled: tuple[tuple[str, float, int], ...] = ()
    """A known team with games of its own: (formation, pooled mean, its corner kicks),
    best first (`common/stats/pooling.py`)."""

    @property
    def beyond_threshold(self) -> bool:
        if self.distance is None or self.threshold is None:
            return False
        return self.distance > self.threshold

    @property
    def formation_spec(self) -> dict[str, Any]:
        return dict(json.loads(self.formation_spec_json))

    @property
    def formation_path(self) -> str | None:
        """The formation's directory or file as the campaign gives it, if it has one."""
        spec = self.formation_spec
        for key in FORMATION_PATH_KEYS:
            if isinstance(spec.get(key), str):
                return str(spec[key])
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "team": self.team,
            "cluster": self.cluster,
            "placed_by": str(self.placed_by),
            "distance": self.distance,
            "corners": self.corners,
            "candidates": [{"cluster": c, "distance": d} for c, d in self.candidates],
            "formation": self.formation,
            "formation_spec": self.formation_spec,
            "mean": self.mean,
            "hdi": list(self.hdi) if self.hdi else None,
            "ratio": self.ratio,
            "games": self.games,
            "status": self.status,
            "reason": self.reason,
            "threshold": self.threshold,
            "beyond_threshold": self.beyond_threshold,
            "evidence": str(self.evidence),
            "pooled": [{"formation": f, "mean": m, "corner_kicks": n} for f, m, n in self.pooled],
        }

    def describe(self) -> str:
        """The human text of `cornerfarm select`."""
        lines = [f"opponent   {self.team}"]
        if self.placed_by is Placement.KNOWN:
            lines.append(f"cluster    {self.cluster} (known team)")
        else:
            others = ", ".join(f"{c} {d:.2f} m" for c, d in self.candidates[1:]) or "none"
            lines.append(
                f"cluster    {self.cluster} ({self.placed_by}: {self.distance:.2f} m over "
                f"{self.corners} corner kick(s); other clusters: {others})"
            )
        if self.beyond_threshold:
            lines.append(
                f"warning    farther than the clustering threshold ({self.threshold:g} m): "
                "it defends unlike every cluster, so the formation is a guess"
            )
        path = self.formation_path
        lines.append(f"formation  {self.formation}" + (f" ({path})" if path else ""))
        sure = []
        if self.mean is not None:
            sure.append(f"posterior mean {self.mean:.3f}")
        if self.hdi is not None:
            sure.append(f"HDI [{self.hdi[0]:.3f}, {self.hdi[1]:.3f}]")
        if self.ratio is not None:
            sure.append(f"ratio {self.ratio:.2f} to the runner-up")
        if self.games is not None:
            sure.append(f"{self.games} games")
        lines.append("success    " + (", ".join(sure) or "no estimate stored"))
        if self.pooled:
            pooled = ", ".join(f"{f} {m:.3f} ({n} kicks)" for f, m, n in self.pooled)
            lines.append(f"decided by {self.evidence}: pooled means {pooled}")
        status = self.status + (f" ({self.reason})" if self.reason else "")
        if status:
            lines.append(f"status     {status}")
        return "\n".join(lines)


def place(
    team: str,
    observed: TeamDistribution | None,
    members: Sequence[Member],
    associations: Sequence[Association],
    formations: Mapping[str, Mapping[str, Any]],
    metric: TeamMetric,
    threshold: float | None = None,
    estimates: Mapping[tuple[str, str], TeamEstimate] | None = None,
) -> Selection:
    """Place `team` (by name, else by its `observed` defence) and give its formation.

    `threshold` (the clustering threshold, if known) only marks a far placement.
    `estimates` (a campaign's `pooling.pool`): a known team with games of its own gets
    the formation its pooled estimates put first, which may not be its cluster's.
    """
    by_name = {m.name: m for m in members}
    if team in by_name:
        chosen = _with_formation(
            team, by_name[team].cluster, Placement.KNOWN, associations, formations
        )
        return _pooled(chosen, estimates or {}, formations, associations)
    if observed is None:
        raise SelectionError(
            f"unknown team {team!r}: it is not one of the {len(by_name)} opponents of the "
            "campaign; give a game log in which it defends corner kicks (--log)"
        )
    if observed.corners == 0:
        raise SelectionError(f"team {team!r} defends no corner kick in the log given")
    candidates = nearest_clusters(observed, members, metric)
    if not candidates:
        raise SelectionError(
            "no cluster has a member with a stored defence, so an unknown team cannot be "
            "compared with any"
        )
    cluster, distance = candidates[0]
    selection = _with_formation(team, cluster, Placement.NEAREST, associations, formations)
    return replace(
        selection,
        distance=distance,
        corners=observed.corners,
        candidates=candidates,
        threshold=threshold,
    )


def nearest_clusters(
    observed: TeamDistribution, members: Sequence[Member], metric: TeamMetric
) -> tuple[tuple[str, float], ...]:
    """Each cluster with the mean distance from `observed` to its members, nearest first
    (members without a stored defence are left out)."""
    try:
        mine = metric.row(observed)
    except InvalidInputError as exc:
        raise SelectionError(f"team {observed.name!r} cannot be placed: {exc}") from exc
    sums: dict[str, list[float]] = {}
    for member in members:
        stored = member.positions if metric.kind is Distance.POSITIONS else member.distribution
        if not stored:
            continue
        try:
            theirs = metric.row(member.defence)
            sums.setdefault(member.cluster, []).append(metric.pair(mine, theirs))
        except InvalidInputError as exc:
            raise SelectionError(f"opponent {member.name!r}: stored defence: {exc}") from exc
    means = ((cluster, math.fsum(d) / len(d)) for cluster, d in sums.items())
    return tuple(sorted(means, key=lambda item: (item[1], item[0])))


def _pooled(
    selection: Selection,
    estimates: Mapping[tuple[str, str], TeamEstimate],
    formations: Mapping[str, Mapping[str, Any]],
    associations: Sequence[Association],
) -> Selection:
    """The known team's formation by its pooled estimates, when it has games of its own."""
    mine = [e for (team, _), e in estimates.items() if team == selection.team]
    if not any(e.n for e in mine):
        return selection
    ranked = sorted(mine, key=lambda e: (-e.mean, e.formation))
    pooled = tuple((e.formation, e.mean, e.n) for e in ranked)
    best = ranked[0]
    if best.formation == selection.formation:
        return replace(selection, pooled=pooled)
    spec = formations.get(best.formation, {"name": best.formation})
    return replace(
        selection,
        formation=best.formation,
        formation_spec_json=json.dumps(dict(spec), sort_keys=True),
        mean=best.mean,
        hdi=None,
        ratio=None,
        games=None,
        status="",
        reason=f"the cluster's formation is {selection.formation}",
        evidence=Evidence.TEAM,
        pooled=pooled,
    )


def _with_formation(
    team: str,
    cluster: str,
    placed_by: Placement,
    associations: Sequence[Association],
    formations: Mapping[str, Mapping[str, Any]],
) -> Selection:
    row = next((a for a in associations if a.cluster == cluster), None)
    if row is None or not row.formation:
        state = f" (status {row.status}: {row.reason})" if row is not None and row.status else ""
        raise SelectionError(
            f"team {team!r} is in cluster {cluster!r}, which has no associated formation "
            f"yet{state}; run the campaign further"
        )
    spec = formations.get(row.formation, {"name": row.formation})
    hdi = (row.hdi_lo, row.hdi_hi) if row.hdi_lo is not None and row.hdi_hi is not None else None
    return Selection(
        team=team,
        cluster=cluster,
        placed_by=placed_by,
        formation=row.formation,
        formation_spec_json=json.dumps(dict(spec), sort_keys=True),
        mean=row.mean,
        hdi=hdi,
        ratio=row.ratio,
        games=row.games,
        status=row.status,
        reason=row.reason,
    )


# --- reading the campaign database and the log -----------------------------------------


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
    """Read the four tables the Selector uses, with SQLite opened read-only."""
    path = Path(db_path)
    if not path.is_file():
        raise StoreError(f"{path}: no such campaign database")
    try:
        connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise StoreError(f"{path}: cannot open the campaign database: {exc}") from exc
    try:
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
