"""The Selector: which of our corner-kick formations to use against a given opponent.

A known opponent (one of the campaign's) gets its cluster's formation, or, when its own
games say otherwise, the one its pooled estimates put first (`common/stats/pooling.py`).
An unknown one is placed by its observed defence: it joins the cluster whose members
are nearest on average (the mean distance, `distance.py`'s, from it to each member with
a stored defence). The answer carries how sure the learned association is: the
formation's posterior mean success rate, its HDI and the ratio to the runner-up, as the
Learner stored them.

This is the pure core: rows in, a frozen Selection out. `data.py` reads the campaign
database (through the store) and the log, and calls it; so does the live Selector.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from cornerfarm.common.errors import InvalidInputError, SelectionError
from cornerfarm.common.opponents.distance import Distance, TeamMetric
from cornerfarm.common.opponents.distributions import TeamDistribution
from cornerfarm.common.situations import Situation, split_key
from cornerfarm.common.stats.association import Association
from cornerfarm.common.stats.pooling import TeamEstimate
from cornerfarm.coordinator.store import ASSOCIATION_STATUS

FORMATION_PATH_KEYS = ("formation_dir", "formation_file")


def formation_path(spec: Mapping[str, Any]) -> str | None:
    """A formation entry's directory or file as the campaign gives it, if it has one."""
    for key in FORMATION_PATH_KEYS:
        if isinstance(spec.get(key), str):
            return str(spec[key])
    return None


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
        return formation_path(self.formation_spec)

    def to_dict(self) -> dict[str, Any]:
        return {
            "team": self.team,
            "situation": split_key(self.cluster)[0].value,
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
        situation, cluster = split_key(self.cluster)
        if situation != Situation.CORNER_KICK:
            lines.append(f"set play   {situation}")
        if self.placed_by is Placement.KNOWN:
            lines.append(f"cluster    {cluster} (known team)")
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
        if self.status:
            lines.append(f"status     {self.status}" + (f" ({self.reason})" if self.reason else ""))
        elif self.reason:  # the team's own games decided: no cluster status applies
            lines.append(f"note       {self.reason}")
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
        state = f" (status {ASSOCIATION_STATUS}: {row.reason})" if row is not None else ""
        raise SelectionError(
            f"team {team!r} is in cluster {cluster!r}, which has no associated formation "
            f"yet{state}; run the campaign further"
        )
    spec = formations.get(row.formation, {"name": row.formation})
    return Selection(
        team=team,
        cluster=cluster,
        placed_by=placed_by,
        formation=row.formation,
        formation_spec_json=json.dumps(dict(spec), sort_keys=True),
        mean=row.mean,
        hdi=row.hdi,
        ratio=row.ratio,
        games=row.games,
        status=ASSOCIATION_STATUS,
        reason=str(row.reason),
    )
