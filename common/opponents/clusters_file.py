"""The clusters file: the Clusterer's output, and what a campaign reads with `clusters_from:`.

YAML, one team a line, distributions and positions at full float precision. A file of
corner kicks alone is one clustering at its top level (as it always was); a file of
several set plays holds `situations: {SITUATION: clustering, ...}`, one clustering per
set play (`common/situations.py`), so a team sits in one cluster per situation. It always
carries the partition and the distance with its support size, so a Selector can place a
team from a new log the same way. Reading it reports
every problem with the file, the line and the key. No scipy here: a worker or a
campaign that reads a clusters file does not pay for the clustering.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import yaml

from cornerfarm.common.errors import ConfigError
from cornerfarm.common.opponents.distributions import (
    MASS_TOLERANCE,
    PLAYERS,
    TeamDistribution,
    Unplaced,
)
from cornerfarm.common.opponents.partition import Partition, default_partition
from cornerfarm.common.situations import SITUATIONS, Situation
from cornerfarm.common.yamlsource import KeyPath, ProblemReader, load_with_lines

METHODS = ("complete", "average", "single", "weighted")
"""Linkages that need no Euclidean embedding (centroid, median and ward do)."""
DEFAULT_METHOD = "complete"
DEFAULT_THRESHOLD = 3.0
"""Metres of mean EMD: two set-ups whose players stand 3 m apart on average are alike."""
TEAM_KEYS = {"name", "corners", "distribution", "positions", "position_error"}
CLUSTER_KEYS = {
    "threshold",
    "method",
    "distance",
    "support",
    "partition",
    "clusters",
    "unplaced",
}


class Distance(StrEnum):
    """Which distance between defences (`distance.py`)."""

    POSITIONS = "positions"
    BLOCKS = "blocks"


DEFAULT_DISTANCE = Distance.POSITIONS
LEGACY_DISTANCE = Distance.BLOCKS
"""What a clusters file or a database that names no distance was made with."""
UNITS = {
    Distance.POSITIONS: "W1 between positions, m per defender",
    Distance.BLOCKS: "EMD between blocks, m per player",
}


@dataclass(frozen=True)
class Cluster:
    """A named group of teams with similar defending set-ups."""

    name: str
    teams: tuple[TeamDistribution, ...]

    @property
    def team_names(self) -> tuple[str, ...]:
        return tuple(team.name for team in self.teams)


@dataclass(frozen=True)
class ClusterSet:
    """The clusters file: how it was made, the partition, the clusters, the unplaced."""

    threshold: float
    method: str
    partition: Partition
    clusters: tuple[Cluster, ...]
    unplaced: tuple[Unplaced, ...] = ()
    distance: Distance = LEGACY_DISTANCE
    support: int = 0
    """Points of every team's compressed positions (0: none stored)."""

    def cluster_of(self, team: str) -> Cluster | None:
        for cluster in self.clusters:
            if team in cluster.team_names:
                return cluster
        return None


def clusters_to_dict(cluster_set: ClusterSet) -> dict[str, Any]:
    partition = cluster_set.partition.to_dict()
    return {
        "threshold": cluster_set.threshold,
        "method": cluster_set.method,
        "distance": str(cluster_set.distance),
        "support": cluster_set.support,
        "partition": {
            "blocks": [_Flow(block) for block in partition["blocks"]],
            "rest": _Flow(partition["rest"]),
        },
        "clusters": [
            {
                "name": cluster.name,
                "teams": [_team_entry(t) for t in cluster.teams],
            }
            for cluster in cluster_set.clusters
        ],
        "unplaced": [_Flow(name=u.name, reason=u.reason) for u in cluster_set.unplaced],
    }


def _team_entry(team: TeamDistribution) -> dict[str, Any]:
    entry = _Flow(name=team.name, corners=team.corners, distribution=list(team.distribution))
    if team.positions:
        entry["position_error"] = team.position_error
        entry["positions"] = [[x, y] for x, y in team.positions]
    return entry


class _Flow(dict[str, Any]):
    """A mapping written on one line ({name: ..., ...}) in the clusters file."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_mapping("tag:yaml.org,2002:map", data, True)
)


def dump_clusters(
    cluster_set: ClusterSet | Mapping[Situation, ClusterSet], path: str | Path
) -> None:
    """Write the clusters file (YAML, distributions at full float precision): one
    clustering, or one per set play (corner kicks alone are written as one)."""
    if isinstance(cluster_set, ClusterSet):
        body = clusters_to_dict(cluster_set)
    elif list(cluster_set) == [Situation.CORNER_KICK]:
        body = clusters_to_dict(cluster_set[Situation.CORNER_KICK])
    else:
        body = {"situations": {str(s): clusters_to_dict(c) for s, c in cluster_set.items()}}
    text = yaml.dump(
        body,
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=False,
        width=100,
    )
    Path(path).write_text(text, encoding="utf-8")


def load_clusters(path: str | Path, situation: Situation = Situation.CORNER_KICK) -> ClusterSet:
    """Read and validate a clusters file's clustering of `situation` (corner kicks by
    default); ConfigError lists every problem with file and key, or says which set plays
    the file holds when it lacks this one."""
    found = load_all_clusters(path)
    if situation not in found:
        held = ", ".join(found)
        raise ConfigError(
            f"{path}: no clustering of {situation} in it (it holds {held}); cluster the "
            f"logs with `cornerfarm cluster --situation {situation}`"
        )
    return found[situation]


def load_all_clusters(path: str | Path) -> dict[Situation, ClusterSet]:
    """Every clustering of a clusters file, by set play."""
    source = Path(path)
    data, lines = load_with_lines(source, defer_twice=True)
    if not (isinstance(data, dict) and "situations" in data):
        return {Situation.CORNER_KICK: _Reader(source, lines).cluster_set(data)}
    if set(data) != {"situations"} or not isinstance(data["situations"], dict):
        raise ConfigError(
            f"{lines.where(('situations',))}: expected only situations: {{SITUATION: "
            "clustering, ...}}"
        )
    out: dict[Situation, ClusterSet] = {}
    problems: list[str] = []
    for name, body in data["situations"].items():
        if name not in SITUATIONS:
            problems.append(f"{lines.where(('situations', name))}: no situation {name!r}; "
                            f"situations: {', '.join(SITUATIONS)}")  # fmt: skip
            continue
        reader = _Reader(source, lines)
        reader.base = ("situations", name)
        try:
            out[Situation(name)] = reader.cluster_set(body)
        except ConfigError as exc:
            problems.extend(exc.problems)
    if problems:
        raise ConfigError(list(dict.fromkeys(problems)))  # each reader saw the file's twice
    return out


class _Reader(ProblemReader):
    support = 0
    base: KeyPath = ()
    """Where the clustering sits in the file (under `situations:` for one of several)."""

    def problem(self, key: KeyPath, text: str) -> None:
        super().problem((*self.base, *key), text)

    def cluster_set(self, data: Any) -> ClusterSet:
        if not isinstance(data, dict):
            where = self.lines.where(self.base) if self.base else str(self.source)
            raise ConfigError(f"{where}: expected a mapping with 'clusters'")
        self.unknown_keys(data, CLUSTER_KEYS, ())
        threshold = data.get("threshold", DEFAULT_THRESHOLD)
        if not _number(threshold) or threshold < 0:
            self.problem(("threshold",), f"expected a number >= 0, got {threshold!r}")
            threshold = DEFAULT_THRESHOLD
        method = data.get("method", DEFAULT_METHOD)
        if method not in METHODS:
            self.problem(("method",), f"expected one of {', '.join(METHODS)}, got {method!r}")
            method = DEFAULT_METHOD
        distance = data.get("distance", LEGACY_DISTANCE)
        if distance not in tuple(Distance):
            known = ", ".join(d.value for d in Distance)
            self.problem(("distance",), f"expected one of {known}, got {distance!r}")
            distance = LEGACY_DISTANCE
        support = data.get("support", 0)
        if not isinstance(support, int) or isinstance(support, bool) or support < 0:
            self.problem(("support",), f"expected a whole number >= 0, got {support!r}")
            support = 0
        if Distance(distance) is Distance.POSITIONS and support == 0:
            self.problem(("support",), "distance 'positions' needs the teams' support size")
        self.support = support
        partition = default_partition()
        if "partition" in data:
            try:
                partition = Partition.from_dict(data["partition"], f"{self.source}: partition")
            except ConfigError as exc:
                self.problems.extend(exc.problems)
        clusters = self.clusters(data.get("clusters"), partition)
        unplaced = self.unplaced(data.get("unplaced", []))
        if Distance(distance) is Distance.POSITIONS:
            for c_index, cluster in enumerate(clusters):
                for team in cluster.teams:
                    if not team.positions:
                        self.problem(
                            ("clusters", c_index, "teams"),
                            f"team {team.name!r} has no positions, which distance "
                            "'positions' needs",
                        )
        if self.problems:
            raise ConfigError(self.problems)
        return ClusterSet(
            float(threshold), method, partition, clusters, unplaced, Distance(distance), support
        )

    def clusters(self, raw: Any, partition: Partition) -> tuple[Cluster, ...]:
        if not isinstance(raw, list):
            self.problem(("clusters",), "expected a list of {name, teams}")
            return ()
        clusters: list[Cluster] = []
        seen_teams: set[str] = set()
        seen_clusters: set[str] = set()
        for index, entry in enumerate(raw):
            key: KeyPath = ("clusters", index)
            if not isinstance(entry, dict) or set(entry) != {"name", "teams"}:
                self.problem(key, "expected {name: TEXT, teams: [...]}")
                continue
            name = entry["name"]
            if not isinstance(name, str) or not name or name in seen_clusters:
                self.problem((*key, "name"), f"expected a new non-empty text, got {name!r}")
                continue
            seen_clusters.add(name)
            teams = []
            if not isinstance(entry["teams"], list) or not entry["teams"]:
                self.problem((*key, "teams"), "expected a non-empty list of teams")
                continue
            for t_index, raw_team in enumerate(entry["teams"]):
                team = self.team(raw_team, (*key, "teams", t_index), partition)
                if team is None:
                    continue
                if team.name in seen_teams:
                    self.problem((*key, "teams", t_index), f"team {team.name!r} is listed twice")
                    continue
                seen_teams.add(team.name)
                teams.append(team)
            clusters.append(Cluster(name, tuple(teams)))
        return tuple(clusters)

    def team(self, raw: Any, key: KeyPath, partition: Partition) -> TeamDistribution | None:
        if not isinstance(raw, dict) or "name" not in raw:
            self.problem(key, "expected {name: TEXT, corners: N, distribution: [...]}")
            return None
        self.unknown_keys(raw, TEAM_KEYS, key)
        name = raw["name"]
        if not isinstance(name, str) or not name:
            self.problem((*key, "name"), f"expected a non-empty text, got {name!r}")
            return None
        corners = raw.get("corners", 0)
        if not isinstance(corners, int) or isinstance(corners, bool) or corners < 0:
            self.problem((*key, "corners"), f"expected a whole number >= 0, got {corners!r}")
            corners = 0
        distribution = raw.get("distribution")
        values: tuple[float, ...] = ()
        if distribution is not None:
            if (
                not isinstance(distribution, list)
                or len(distribution) != partition.size
                or not all(_number(v) and v >= 0 for v in distribution)
            ):
                self.problem(
                    (*key, "distribution"),
                    f"expected {partition.size} numbers >= 0 (one per block of the partition)",
                )
                return None
            if abs(sum(distribution) - PLAYERS) > MASS_TOLERANCE * PLAYERS:
                self.problem(
                    (*key, "distribution"),
                    f"expected numbers summing to {PLAYERS}, got {sum(distribution):.6g}",
                )
                return None
            values = tuple(float(v) for v in distribution)
        points, error = self.positions(raw, key)
        return TeamDistribution(name, corners, values, (), points, error)

    def positions(
        self, raw: dict[str, Any], key: KeyPath
    ) -> tuple[tuple[tuple[float, float], ...], float]:
        """A team's compressed positions and their error bound, checked (none: ())."""
        points = raw.get("positions")
        error = raw.get("position_error", 0.0)
        if not _number(error) or error < 0:
            self.problem((*key, "position_error"), f"expected a number >= 0, got {error!r}")
            error = 0.0
        if points is None:
            return (), 0.0
        if (
            not isinstance(points, list)
            or len(points) != self.support
            or not all(
                isinstance(p, list) and len(p) == 2 and all(_number(v) for v in p) for p in points
            )
        ):
            self.problem(
                (*key, "positions"),
                f"expected {self.support} pairs [x, y] of numbers (the file's support)",
            )
            return (), 0.0
        return tuple((float(x), float(y)) for x, y in points), float(error)

    def unplaced(self, raw: Any) -> tuple[Unplaced, ...]:
        if not isinstance(raw, list):
            self.problem(("unplaced",), "expected a list of {name, reason}")
            return ()
        out = []
        for index, entry in enumerate(raw):
            if (
                not isinstance(entry, dict)
                or not isinstance(entry.get("name"), str)
                or not isinstance(entry.get("reason", ""), str)
            ):
                self.problem(("unplaced", index), "expected {name: TEXT, reason: TEXT}")
                continue
            out.append(Unplaced(entry["name"], entry.get("reason", "")))
        return tuple(out)


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
