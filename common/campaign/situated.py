"""A campaign file's set plays: its `situations:`, each formation's, each opponent's
cluster in each and (synthetic) its true rates in each; every problem named.

    situations:
      - corner_kick                                   # the default, alone
      - {name: free_kick, spots: [[27.5, 0], [30, 14]]}
      - {name: kick_in, success: [goal, shot_on_target, box_possession]}
    formations:
      - {name: K1, situations: [corner_kick, kick_in], ...}
    opponents:
      - {name: ZoneA, cluster: zonal, clusters: {free_kick: wall}, ...}
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from cornerfarm.common import messages as wire
from cornerfarm.common.campaign.model import Formation, Opponent, SituationPlan
from cornerfarm.common.campaign.rcss_spec import OUR_HOME_FILE as OUR_ROLE
from cornerfarm.common.campaign.rcss_spec import THEIR_HOME_FILE as THEIR_ROLE
from cornerfarm.common.campaign.sections import SectionReader
from cornerfarm.common.opponents.clusters_file import ClusterSet
from cornerfarm.common.opponents.distributions import TeamDistribution
from cornerfarm.common.situations import (
    KEY_SEPARATOR,
    KINDS,
    SITUATIONS,
    Situation,
    Spot,
    spot_problem,
)
from cornerfarm.common.yamlsource import KeyPath, ProblemReader


def read_situations(
    reader: SectionReader, data: Any, success: tuple[str, ...]
) -> tuple[SituationPlan, ...]:
    """The campaign's set plays; `success` is `games.success`, each situation's default
    (a kick-in's adds its own outcome, box_possession)."""
    key: KeyPath = ("situations",)
    if data is None:
        return (SituationPlan(Situation.CORNER_KICK, (), success),)
    if not isinstance(data, list) or not data:
        reader.problem(key, f"expected a list of set plays (one of {', '.join(SITUATIONS)})")
        return (SituationPlan(Situation.CORNER_KICK, (), success),)
    out: list[SituationPlan] = []
    for i, entry in enumerate(data):
        at: KeyPath = (*key, i)
        entry = {"name": entry} if isinstance(entry, str) else entry
        if not isinstance(entry, dict):
            reader.problem(at, f"expected a set play's name or {{name, spots, success}}, got "
                           f"{entry!r}")  # fmt: skip
            continue
        reader.unknown_keys(entry, {"name", "spots", "success"}, at)
        name = entry.get("name")
        if name not in SITUATIONS:
            reader.problem((*at, "name"), f"no situation {name!r}; situations: "
                           f"{', '.join(SITUATIONS)}")  # fmt: skip
            continue
        situation = Situation(name)
        if situation in {s.situation for s in out}:
            reader.problem((*at, "name"), f"situation {name} is listed twice")
            continue
        kind = KINDS[situation]
        spots = _spots(reader, entry, at, situation)
        own = tuple(dict.fromkeys((*success, *kind.outcomes)))
        wanted = reader.outcome_names(entry, at, own)
        out.append(SituationPlan(situation, spots, tuple(wanted)))
    return tuple(out) or (SituationPlan(Situation.CORNER_KICK, (), success),)


def _spots(
    reader: ProblemReader, entry: dict[str, Any], at: KeyPath, situation: Situation
) -> tuple[Spot, ...]:
    if "spots" not in entry:
        return KINDS[situation].default_spots
    raw = entry["spots"]
    if situation == Situation.CORNER_KICK:
        reader.problem((*at, "spots"), "corner kicks are staged where the referee puts them; "
                       "give no spots")  # fmt: skip
        return ()
    if not isinstance(raw, list) or not 1 <= len(raw) <= wire.MAX_SPOTS:
        reader.problem((*at, "spots"), f"expected 1 to {wire.MAX_SPOTS} spots [x, y], got {raw!r}")
        return ()
    spots: list[Spot] = []
    for j, spot in enumerate(raw):
        if (
            not isinstance(spot, list)
            or len(spot) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in spot)
            or not all(math.isfinite(v) for v in spot)
        ):
            reader.problem((*at, "spots", j), f"expected a place [x, y] in metres, got {spot!r}")
            continue
        place = (float(spot[0]), float(spot[1]))
        problem = spot_problem(situation, place)
        if problem is not None:
            reader.problem((*at, "spots", j), f"{situation}: {problem}")
            continue
        spots.append(place)
    return tuple(spots)


def formation_situations(
    reader: ProblemReader, entry: dict[str, Any], at: KeyPath, studied: tuple[SituationPlan, ...]
) -> tuple[Situation, ...]:
    """A formation's `situations:` (absent: every situation of the campaign)."""
    if "situations" not in entry:
        return ()
    raw = entry["situations"]
    raw = [raw] if isinstance(raw, str) else raw
    names = {s.situation.value for s in studied}
    if not isinstance(raw, list) or not raw:
        reader.problem((*at, "situations"), f"expected a list of set plays, got {raw!r}")
        return ()
    out: list[Situation] = []
    for j, name in enumerate(raw):
        if name not in names:
            reader.problem((*at, "situations", j), f"{name!r} is not a situation of this "
                           f"campaign ({', '.join(sorted(names))})")  # fmt: skip
            continue
        out.append(Situation(name))
    return tuple(dict.fromkeys(out))


def opponent_clusters(
    reader: ProblemReader, entry: dict[str, Any], at: KeyPath, studied: tuple[SituationPlan, ...]
) -> dict[Situation, str]:
    """An opponent's `clusters: {situation: cluster}` (where not its `cluster`)."""
    raw = entry.get("clusters")
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        reader.problem((*at, "clusters"), f"expected {{situation: cluster}}, got {raw!r}")
        return {}
    names = {s.situation.value for s in studied}
    out: dict[Situation, str] = {}
    for name, cluster in raw.items():
        if name not in names:
            reader.problem((*at, "clusters", name), f"{name!r} is not a situation of this "
                           f"campaign ({', '.join(sorted(names))})")  # fmt: skip
        elif not isinstance(cluster, str | int) or isinstance(cluster, bool) or cluster == "":
            reader.problem((*at, "clusters", name), f"expected a cluster name, got {cluster!r}")
        else:
            out[Situation(name)] = str(cluster)
            cluster_name_problem(reader, str(cluster), (*at, "clusters", name))
    return out


def cluster_name_problem(reader: ProblemReader, cluster: str, at: KeyPath) -> None:
    """A cluster's name is part of its pairings' keys (`situation:cluster`)."""
    if KEY_SEPARATOR in cluster:
        reader.problem(at, f"a cluster's name may not hold {KEY_SEPARATOR!r}, got {cluster!r}")


def split_rates(
    reader: ProblemReader, raw: Any, at: KeyPath, studied: tuple[SituationPlan, ...]
) -> tuple[Any, dict[Situation, Any]]:
    """`true_rates` as {formation: rate} (every situation) or {situation: {formation:
    rate}}: (the first form or None, the second's mapping)."""
    if not isinstance(raw, dict) or not any(k in SITUATIONS for k in raw):
        return raw, {}
    names = {s.situation.value for s in studied}
    per: dict[Situation, Any] = {}
    for name, rates in raw.items():
        if name not in names:
            reader.problem((*at, "true_rates", name), f"{name!r} is not a situation of this "
                           f"campaign ({', '.join(sorted(names))}); give rates per situation "
                           "or per formation, not both")  # fmt: skip
            continue
        per[Situation(name)] = rates
    for s in studied:
        if s.situation not in per:
            reader.problem((*at, "true_rates"), f"missing the rates in situation {s.situation}")
    return None, per


def formations_fit(
    reader: ProblemReader,
    formations: list[Formation],
    opponents: list[Opponent],
    studied: tuple[SituationPlan, ...],
) -> None:
    """Every situation has a formation to play, and a team laid out from one formation
    file (`formation_file`) has it in the role the situation reads (helios-base reads
    one file per set play: `common/situations.py`)."""
    for s in studied:
        if formations and not any(f.plays(s.situation) for f in formations):
            reader.problem(("formations",), f"no formation plays situation {s.situation}")
    for i, f in enumerate(formations):
        for s in studied:
            if f.plays(s.situation):
                _role(reader, ("formations", i), f.spec, s.situation, ours=True)
    for i, o in enumerate(opponents):
        for s in studied:
            _role(reader, ("opponents", i), o.spec, s.situation, ours=False)


def _role(
    reader: ProblemReader,
    at: KeyPath,
    spec: dict[str, Any],
    situation: Situation,
    ours: bool,
) -> None:
    if "formation_file" not in spec:
        return
    role = spec.get("formation_role", OUR_ROLE if ours else THEIR_ROLE)
    needed = KINDS[situation].role(ours)
    if role != needed:
        reader.problem((*at, "formation_role"), f"{spec.get('name')}: {situation} reads "
                       f"{needed}, but its formation_file stands for {role}; give "
                       f"formation_role: {needed}, or a formation_dir"
                       + (", or list its situations" if ours else ""))  # fmt: skip


def apply_situation_clusters(
    reader: ProblemReader,
    opponents: list[Opponent],
    clusterings: Mapping[Situation, ClusterSet] | None,
    studied: tuple[SituationPlan, ...],
    source: Any,
) -> tuple[list[Opponent], dict[Situation, tuple[tuple[Opponent, ...], dict[str, Any]]]]:
    """With a clusters file: every studied set play must be clustered in it, and each
    opponent takes its cluster there. Returns the opponents and, per set play other than
    corners, the clustering's teams (as Opponents) and settings (for the Selector)."""
    if clusterings is None:
        return opponents, {}
    for s in studied:
        if s.situation not in clusterings:
            reader.problem(("clusters_from",), f"{source} holds no clustering of {s.situation} "
                           f"(it holds {', '.join(clusterings)}); cluster the logs with "
                           f"`cornerfarm cluster --situation {s.situation}`")  # fmt: skip
    if Situation.CORNER_KICK not in clusterings and any(
        s.situation == Situation.CORNER_KICK for s in studied
    ):
        return opponents, {}
    out: list[Opponent] = []
    for i, opponent in enumerate(opponents):
        clusters = dict(opponent.clusters)
        for s in studied:
            found = clusterings.get(s.situation)
            if s.situation == Situation.CORNER_KICK or found is None:
                continue
            cluster = found.cluster_of(opponent.name)
            given = opponent.clusters.get(s.situation)
            if cluster is None:
                if given is None:
                    reader.problem(("opponents", i, "name"), f"opponent {opponent.name!r} is "
                                   f"not in the clusters file's clustering of {s.situation} "
                                   f"and has no cluster there here")  # fmt: skip
                continue
            if given is not None and given != cluster.name:
                reader.problem(("opponents", i, "clusters", str(s.situation)),
                               f"opponent {opponent.name!r} is in cluster {given!r} here but "
                               f"in {cluster.name!r} in the clusters file")  # fmt: skip
            clusters[s.situation] = cluster.name
        out.append(dataclasses.replace(opponent, clusters=clusters))
    extra: dict[Situation, tuple[tuple[Opponent, ...], dict[str, Any]]] = {}
    for s in studied:
        found = clusterings.get(s.situation)
        if s.situation == Situation.CORNER_KICK or found is None:
            continue
        members = tuple(member(t, c.name) for c in found.clusters for t in c.teams)
        settings = {
            "threshold": found.threshold,
            "distance": str(found.distance),
            "support": found.support,
            "partition": found.partition.to_dict(),
        }
        extra[s.situation] = (members, settings)
    return out, extra


def member(team: TeamDistribution, cluster: str) -> Opponent:
    """A clusters file's team as an Opponent of `cluster` (played or not: the Selector
    keeps every one)."""
    return Opponent(
        team.name,
        cluster,
        {},
        {},
        tuple(team.distribution),
        team.corners,
        team.positions,
        team.position_error,
    )
