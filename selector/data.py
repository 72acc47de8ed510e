"""The Selector's data: the campaign database read through the store (read-only), a log
or a bus query turned into an observed defence, and the answer from the pure core
(`placement.py`).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornerfarm.common.errors import (
    ConfigError,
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
from cornerfarm.common.situations import PLURALS, Situation, one, split_key
from cornerfarm.common.stats.association import Association
from cornerfarm.common.stats.pooling import TeamEstimate
from cornerfarm.coordinator.schema import OpponentRow
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.table import pooled_estimates
from cornerfarm.coordinator.teamtable import parsed
from cornerfarm.selector.placement import Member, Selection, place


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
    situation: Situation = Situation.CORNER_KICK
    """The set play these members, clusters and formations are of."""

    @property
    def support(self) -> int | None:
        """Points a new team's positions are compressed to: the members' own."""
        sizes = {len(m.positions) for m in self.members if m.positions}
        return sizes.pop() if len(sizes) == 1 else None

    @property
    def metric(self) -> TeamMetric:
        return TeamMetric(self.distance, self.partition)


def read_db(db_path: str | Path, situation: Situation = Situation.CORNER_KICK) -> SelectorData:
    """What the Selector needs of a campaign database to answer for one set play, read
    through the store (read-only) in one snapshot: a coordinator folding meanwhile
    commits either before or after it, so the posteriors and the ledger always agree."""
    store = Store.read_only(Path(db_path))
    try:
        with store.snapshot():
            studied = store.teams.situations()
            if situation != Situation.CORNER_KICK and situation not in studied:
                raise SelectionError(
                    f"{db_path}: the campaign studies no {situation}; it studies "
                    f"{', '.join(studied) or 'nothing yet'}"
                )
            return _read(store, situation)
    except sqlite3.Error as exc:
        raise StoreError(
            f"{db_path}: not a campaign database the Selector can read: {exc}"
        ) from exc
    finally:
        store.close()


def studied_situations(db_path: str | Path) -> list[Situation]:
    """The set plays a campaign database holds, in the campaign's order."""
    store = Store.read_only(Path(db_path))
    try:
        return store.teams.situations()
    finally:
        store.close()


def _read(store: Store, situation: Situation) -> SelectorData:
    path = store.path
    if situation == Situation.CORNER_KICK:
        rows = store.teams.opponent_rows()
        raw = store.meta("partition")
        where = "meta"
        settings = {
            "partition": parsed(path, raw, "meta['partition']", dict) if raw else None,
            "threshold": store.meta("threshold"),
            "distance": store.meta("distance"),
        }
    else:  # the clusters file's teams of this set play, and the played ones
        rows = store.teams.situation_members(situation)
        named = {r.name for r in rows}
        rows += [
            OpponentRow(name, key, True)
            for name, key in store.teams.opponents()
            if split_key(key)[0] == situation and name not in named
        ]
        raw = store.meta("situation_clusterings")
        where = f"meta['situation_clusterings'][{str(situation)!r}]"
        held = parsed(path, raw, "meta['situation_clusterings']", dict) if raw else {}
        settings = held.get(str(situation), {})
    members = tuple(
        Member(o.name, o.cluster, o.distribution, o.corners, o.positions, o.position_error)
        for o in rows
    )
    partition = default_partition()
    data = settings.get("partition")
    if data:
        try:
            partition = Partition.from_dict(data, f"{path}: {where}['partition']")
        except ConfigError as exc:
            raise StoreError(f"{path}: the stored partition is not valid: {exc}") from exc
    threshold = None
    raw = settings.get("threshold")
    if raw is not None:
        try:
            threshold = float(raw)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{path}: {where}['threshold'] is not a number: {raw!r}") from exc
    distance = LEGACY_DISTANCE
    raw = settings.get("distance")
    if raw:
        try:
            distance = Distance(raw)
        except ValueError as exc:
            raise StoreError(f"{path}: {where}['distance'] is unknown: {raw!r}") from exc
    kappa, estimates = pooled_estimates(store, situation)
    return SelectorData(
        members,
        tuple(a for a in store.association() if split_key(a.cluster)[0] == situation),
        store.teams.formation_specs(),
        partition,
        threshold,
        distance,
        estimates,
        kappa,
        situation,
    )


def select(
    db_path: str | Path,
    team: str | None = None,
    log: str | Path | None = None,
    *,
    us: str | None = None,
    situation: Situation = Situation.CORNER_KICK,
) -> Selection:
    """The formation to use against `team`, or against the opponent playing in `log`, at
    the set play `situation`.

    With a log and no team, the opponent is the log's one team with defended corner
    kicks that is not `us`. Raises SelectionError when the opponent cannot be placed.
    """
    data = read_db(db_path, situation)
    known = {m.name for m in data.members}
    if team is not None and (log is None or team in known):
        return _place_known(team, data)
    if log is None:
        raise SelectionError("name the opponent (team) or give a game log it played (log)")
    collection = collect([log], data.partition, data.support, situation)
    if collection.problems:
        raise LogFormatError(collection.problems[0].message)
    observed = {t.name: t for t in collection.teams}
    everyone = sorted([*observed, *(u.name for u in collection.unplaced)])
    if team is None:
        theirs = [name for name in observed if name != us]
        if len(theirs) != 1:
            found = ", ".join(theirs) or "none"
            raise SelectionError(
                f"{log}: cannot tell the opponent: teams defending {PLURALS[situation]} other "
                f"than ours: {found}; name it with --team (or ours with --us)"
            )
        team = theirs[0]
        if team in known:
            return _place_known(team, data)
    if team not in observed:
        reason = (
            f"defends no {one(situation)} in it"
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
    data = read_db(db_path, query.situation)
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
