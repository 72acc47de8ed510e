"""A campaign: which formations meet which opponents, how they are compared, where.

Frozen values only; `loader.load_campaign` builds them from a campaign file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from cornerfarm.common.situations import Situation, Spot, pairing_cluster, split_key
from cornerfarm.common.stats.policy import DecisionPolicy

DEFAULT_CORNER_KICKS = 37
"""Corner kicks staged per game (the paper's scripts ran about 37)."""
DEFAULT_SUCCESS = ("goal",)
DEFAULT_RETRY_LIMIT = 3
"""Failed attempts of one job before its pairing is flagged and the job given up."""
DEFAULT_JOB_LEASE_S = 120.0
"""A leased job not renewed for this long is handed to another worker."""
DEFAULT_PER_TEAM_MIN_GAMES = 10
DEFAULT_ODD_ALPHA = 0.01
"""The chance that any honest worker is ever flagged odd, while at most
DEFAULT_ODD_WORKERS workers play (`common/stats/odd_workers.py`)."""
DEFAULT_ODD_WORKERS = 16
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_PREFIX = "cornerfarm"


class SeedPolicy(StrEnum):
    """How a game's seed is chosen."""

    PER_JOB = "per-job"
    """Each game its own seed, from the campaign's seed and the game's place in its pairing."""
    FIXED = "fixed"
    """Every game the campaign's seed."""


class BusMode(StrEnum):
    """How a process joins the bus (Zenoh's modes that the farm uses)."""

    ROUTER = "router"
    """Listens on endpoints; others connect to it (the coordinator, by default)."""
    CLIENT = "client"
    """Connects to one or more routers."""


class Backend(StrEnum):
    """What plays a campaign's games."""

    SYNTHETIC = "synthetic"
    """Draws each corner kick from the formation's given rate against the opponent."""
    RCSS = "rcss"
    """Real games: rcssserver, the two teams and the trainer (worker/rcss/)."""


SEED_POLICIES = tuple(SeedPolicy)
BUS_MODES = tuple(BusMode)
BACKENDS = tuple(Backend)

TOP_KEYS = {
    "campaign",
    "seed",
    "formations",
    "opponents",
    "decision",
    "games",
    "backend",
    "bus",
    "store",
    "per_team",
    "clusters_from",
    "description",
    "pins",
    "odd_workers",
    "situations",
}
DECISION_KEYS = {
    "check_order",
    "prior",
    "mass",
    "rope",
    "rule",
    "hdi_shortcut",
    "delta",
    "allocation",
    "block_games",
    "goal",
    "max_games",
    "top_two_beta",
    "threshold",
    "tie_break",
    "unit",
}
GAMES_KEYS = {"corner_kicks", "success", "seed_policy", "retry_limit"}
BUS_KEYS = {
    "mode",
    "listen",
    "connect",
    "lease_ms",
    "job_lease_s",
    "prefix",
    "zenoh_config",
    "zenoh",
}


@dataclass(frozen=True)
class Formation:
    """One of our formations, and how the backend launches our team with it."""

    name: str
    spec: dict[str, Any]
    situations: tuple[Situation, ...] = ()
    """The set plays it is played in (empty: every one of the campaign)."""

    def plays(self, situation: Situation) -> bool:
        return not self.situations or situation in self.situations


@dataclass(frozen=True)
class Opponent:
    """One opponent team, its cluster, how it is launched, and (synthetic) true rates."""

    name: str
    cluster: str
    spec: dict[str, Any]
    true_rates: dict[str, float] = field(default_factory=dict)
    distribution: tuple[float, ...] | None = None
    corners: int | None = None
    positions: tuple[tuple[float, float], ...] = ()
    """Its defenders' compressed positions, from the clusters file (for the Selector)."""
    position_error: float = 0.0
    clusters: dict[Situation, str] = field(default_factory=dict)
    """Its cluster in a situation, where it is not `cluster` (one per situation)."""
    situation_rates: dict[Situation, dict[str, float]] = field(default_factory=dict)
    """(synthetic) true rates in a situation, where they are not `true_rates`."""

    def cluster_in(self, situation: Situation) -> str:
        return self.clusters.get(situation, self.cluster)

    def rates_in(self, situation: Situation) -> dict[str, float]:
        return self.situation_rates.get(situation, self.true_rates)


@dataclass(frozen=True)
class SituationPlan:
    """One set play a campaign studies: where it is staged and what counts as success."""

    situation: Situation
    spots: tuple[Spot, ...] = ()
    """Ball places, attackers' frame (attacking x = +52.5), cycled set play by set play;
    none for corner kicks (the referee's corners)."""
    success: tuple[str, ...] = DEFAULT_SUCCESS


@dataclass(frozen=True)
class GamesSettings:
    corner_kicks: int = DEFAULT_CORNER_KICKS
    success: tuple[str, ...] = DEFAULT_SUCCESS
    seed_policy: SeedPolicy = SeedPolicy.PER_JOB
    retry_limit: int = DEFAULT_RETRY_LIMIT


@dataclass(frozen=True)
class BusSettings:
    mode: BusMode = BusMode.ROUTER
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    connect: tuple[str, ...] = ()
    lease_ms: int | None = None
    job_lease_s: float = DEFAULT_JOB_LEASE_S
    prefix: str = DEFAULT_PREFIX
    zenoh_config: Path | None = None
    zenoh: dict[str, Any] = field(default_factory=dict)
    """Raw Zenoh settings, key path -> value (e.g. TLS or user/password), applied last."""


@dataclass(frozen=True)
class OddWorkerSettings:
    """The odd-worker check: a worker whose success rate on a pairing differs from the
    other workers' there is flagged (`common/stats/odd_workers.py`)."""

    alpha: float = DEFAULT_ODD_ALPHA
    workers: int = DEFAULT_ODD_WORKERS
    """The error bound holds while at most this many workers have played."""


@dataclass(frozen=True)
class Campaign:
    name: str
    seed: int
    formations: tuple[Formation, ...]
    opponents: tuple[Opponent, ...]
    decision: DecisionPolicy
    games: GamesSettings
    backend: Backend
    backend_params: dict[str, Any]
    bus: BusSettings
    store_path: Path
    per_team: bool = False
    per_team_min_games: int = 0
    """With per_team: each (team, formation) pair of a decided cluster is topped up to
    this many games, so every team's own best formation can be checked (Table 2)."""
    members: tuple[Opponent, ...] = ()
    """Teams of the clusters file that are not played, kept for the Selector."""
    partition: dict[str, Any] | None = None
    threshold: float | None = None
    distance: str | None = None
    """The clusters file's distance between defences ("positions" or "blocks")."""
    support: int = 0
    source: Path | None = None
    fingerprint: str = ""
    """Hash of what decides the campaign's results; a database of another is refused."""
    pins: dict[str, str] = field(default_factory=dict)
    """What every result must have been played with, item -> value
    (`common/campaign/pins.py`); items not named here are pinned by the first result
    folded that reports them. Not part of the fingerprint: pins may be added later."""
    odd_workers: OddWorkerSettings = field(default_factory=OddWorkerSettings)
    situations: tuple[SituationPlan, ...] = (SituationPlan(Situation.CORNER_KICK),)
    situation_members: dict[Situation, tuple[Opponent, ...]] = field(default_factory=dict)
    """Set plays other than corners clustered in the clusters file: every team of that
    clustering (played or not) with its cluster and defence there, for the Selector."""
    situation_clusterings: dict[Situation, dict[str, Any]] = field(default_factory=dict)
    """Their clusterings' threshold, distance and support (the Selector places by them)."""

    @property
    def clusters(self) -> tuple[str, ...]:
        """The pairings' cluster keys (`common/situations.py`): situation by situation,
        each's clusters in the order they first appear among the opponents."""
        return tuple(
            dict.fromkeys(
                pairing_cluster(s.situation, o.cluster_in(s.situation))
                for s in self.situations
                for o in self.opponents
            )
        )

    @property
    def corners_only(self) -> bool:
        return [s.situation for s in self.situations] == [Situation.CORNER_KICK]

    @property
    def pairing_count(self) -> int:
        """(cluster key, formation, opponent) triples: what the campaign can play."""
        return sum(len(self.formations_of(c)) * len(self.opponents_of(c)) for c in self.clusters)

    def situation_of(self, cluster: str) -> SituationPlan:
        """The set play a cluster key belongs to."""
        situation, _ = split_key(cluster)
        return next(s for s in self.situations if s.situation == situation)

    def opponents_of(self, cluster: str) -> tuple[Opponent, ...]:
        situation, name = split_key(cluster)
        return tuple(o for o in self.opponents if o.cluster_in(situation) == name)

    def formations_of(self, cluster: str) -> tuple[Formation, ...]:
        """The formations that compete in a cluster key's situation."""
        situation, _ = split_key(cluster)
        return tuple(f for f in self.formations if f.plays(situation))

    def formation(self, name: str) -> Formation:
        return next(f for f in self.formations if f.name == name)

    def opponent(self, name: str) -> Opponent:
        return next(o for o in self.opponents if o.name == name)
