"""The coordinator's bookkeeping: leases, folds, re-issues and planning, on the store.

No bus here. Each public method is one step of the farm's protocol and runs inside a
store transaction opened by the caller, so that a batch of steps is committed once,
before any reply leaves (group commit). Time comes in as an argument.
"""

from __future__ import annotations

import logging
import math
import secrets
from collections.abc import Callable

import numpy as np

from cornerfarm.common.campaign.model import Campaign, SeedPolicy
from cornerfarm.common.messages import (
    LEASE_TOKEN_HEX,
    Ack,
    Job,
    Result,
    WorkerStatus,
)
from cornerfarm.common.stats.allocation import opponent_turn
from cornerfarm.common.stats.association import Association, FormationState
from cornerfarm.common.stats.beta import BetaPosterior
from cornerfarm.common.stats.compare import Verdict
from cornerfarm.common.stats.planner import (
    ArmCounts,
    ClusterPlan,
    PairVerdict,
    plan_cluster,
    round_counts,
)
from cornerfarm.common.stats.policy import Goal, Rule
from cornerfarm.coordinator.events import Event
from cornerfarm.coordinator.folding import ResultDesk
from cornerfarm.coordinator.gate import Gate
from cornerfarm.coordinator.leases import LeaseBook
from cornerfarm.coordinator.oddwatch import OddWatch
from cornerfarm.coordinator.rejections import RejectionLog
from cornerfarm.coordinator.store import JobRow, Store
from cornerfarm.coordinator.workers import WorkerBook

log = logging.getLogger(__name__)

REPLAN_EVERY_S = 0.05
"""top-two: a cluster with new results is replanned at most this often (unless starved)."""
STATUS_REFRESH_S = 1.0
"""blocks: a cluster with games in flight is replanned this often, for its statuses."""
HOUSEKEEPING_S = 60.0


class Engine:
    """The farm's state machine for one campaign, over its store."""

    def __init__(
        self,
        campaign: Campaign,
        store: Store,
        new_token: Callable[[], str] = lambda: secrets.token_hex(LEASE_TOKEN_HEX // 2),
    ) -> None:
        """`new_token`: each leased attempt's secret (128 bits of the system's CSPRNG)."""
        self.campaign = campaign
        self.store = store
        self.plans: dict[str, ClusterPlan] = {}
        self.workers = WorkerBook()
        self.workers.seed(store.worker_sums())
        self.alive: set[str] = set()
        """Workers whose liveliness token is up (the node keeps it)."""
        self.rejections = RejectionLog()
        self.last_housekeeping = 0.0
        self.rejected = store.rejection_count()
        self.associations: dict[str, Association] = {r.cluster: r for r in store.association()}
        """Decided clusters: sticky, whatever later games do to the posteriors."""
        self.validation_pending: dict[str, int] = {}
        self.gate = Gate(campaign, store)
        """Who may still play, and with what (pins, shut-out and excluded workers)."""
        self.odd = OddWatch(
            campaign.odd_workers,
            campaign.pairing_count,
            dirty=set(campaign.clusters),
        )
        self.leases = LeaseBook(
            campaign,
            store,
            self.workers,
            self.gate,
            new_token=new_token,
            unwanted=self.unwanted,
            keep=self._unforgettable,
        )
        self.dirty: set[str] = set()
        """Clusters with new folds, replanned once per batch (replan_dirty)."""
        self.last_replan: dict[str, float] = {}
        self.results = ResultDesk(
            campaign,
            store,
            self.gate,
            self.leases,
            self.workers,
            self.odd,
            reject=self.reject,
            unwanted=self.unwanted,
            keep=self._unforgettable,
            touched=self.dirty.add,
        )

    # -- planning --------------------------------------------------------------------
    def replan_all(self, now: float) -> None:
        for cluster in self.campaign.clusters:
            self.replan(cluster, now)

    def replan_dirty(self, now: float) -> None:
        """Replan the clusters that received results, when planning can change something.

        blocks: the planner decides only once a round is back, so a cluster with games in
        flight waits (its statuses are refreshed once a second for the dashboard).
        top-two, balanced: at most every REPLAN_EVERY_S, or at once when its queue runs
        short; the GLR and odds rules are valid at any stopping time, so looking a little
        less often is safe.
        """
        for cluster in self.campaign.clusters:
            if cluster in self.dirty and self._worth_replanning(cluster, now):
                self.replan(cluster, now)
                self.dirty.discard(cluster)

    def _worth_replanning(self, cluster: str, now: float) -> bool:
        since = now - self.last_replan.get(cluster, -math.inf)
        by_round = cluster in self.associations or self.campaign.decision.allocation.by_round
        if since >= (STATUS_REFRESH_S if by_round else REPLAN_EVERY_S):
            return True
        in_flight = sum(self.store.jobs.in_flight(cluster).values())
        if by_round:
            return in_flight == 0
        return in_flight <= max(self.workers.total_asked(), 1)

    @property
    def replan_soon(self) -> bool:
        """A cluster deciding after every fold waits for a deferred replan: look again within
        milliseconds. (A blocks cluster waits for its round, which a fold ends.)"""
        return bool(self.dirty) and not self.campaign.decision.allocation.by_round

    def replan(self, cluster: str, now: float) -> ClusterPlan:
        """Ask the planner what the cluster needs now; persist decisions and new jobs."""
        self.last_replan[cluster] = now
        formations = [f.name for f in self.campaign.formations_of(cluster)]
        counts = self.store.posteriors(cluster)
        rule = self.campaign.decision.rule
        series = self.store.series(cluster) if rule in (Rule.ODDS, Rule.GLR) else {}
        arms = {
            f: ArmCounts(*counts[(cluster, f)], series.get(f, ()), self._rounds(cluster, f, series))
            for f in formations
        }
        in_flight = self.store.jobs.in_flight(cluster)
        decided = [
            PairVerdict(better, worse, Verdict(verdict), detail)
            for better, worse, verdict, detail in self.store.decided(cluster)
        ]
        folded = sum(a.games for a in arms.values())
        index = self.campaign.clusters.index(cluster)
        rng = np.random.default_rng([self.campaign.seed, index, folded, sum(in_flight.values())])
        plan = plan_cluster(
            cluster,
            arms,
            in_flight,
            decided,
            self.campaign.decision,
            rng,
            self._capacity(cluster, in_flight),
            blocked=self._blocked(cluster),
            failed=self.store.jobs.failed_attempts(cluster),
        )
        known = {(d.better, d.worse) for d in decided}
        new = [d for d in plan.decided if (d.better, d.worse) not in known]
        self.store.add_decided(
            cluster, [(d.better, d.worse, d.verdict, d.detail) for d in new], now
        )
        retires = self.campaign.decision.goal == Goal.BEST
        for d in new:
            log.info(
                "coordinator: cluster %s: %s %s %s (%s)%s",
                cluster,
                d.better,
                "=" if d.verdict == Verdict.EQUAL else ">",
                d.worse,
                d.detail,
                f"; {d.worse} retired" if retires else "",
            )
        if new and not self.campaign.per_team:
            for status in plan.formations:  # its queued games are not needed any more
                if status.status == FormationState.RETIRED:
                    self.store.jobs.cancel_queued(cluster, now, formation=status.formation)
        stored = self.associations.get(cluster)
        if stored is None and plan.finished and plan.association is not None:
            stored = a = plan.association
            self.associations[cluster] = stored
            self.store.set_association(stored)
            self.store.jobs.cancel_queued(cluster, now)
            log.info(
                "coordinator: cluster %s -> %s (%s, %d games)",
                cluster,
                a.formation,
                a.reason,
                a.games,
            )
        elif stored is None:
            self._schedule(cluster, plan.schedule, now)
        if stored is not None and self.campaign.per_team:
            self.validation_pending[cluster] = self._validation_games(cluster, now)
        self.plans[cluster] = plan
        return plan

    def _rounds(
        self, cluster: str, formation: str, series: dict[str, tuple[tuple[int, int], ...]]
    ) -> tuple[int, int] | None:
        """GLR's counts of one formation: its complete rounds of the opponents it meets."""
        rotation = len(self._playable(cluster, formation))
        if self.campaign.decision.rule != Rule.GLR or rotation == 0:
            return None
        return round_counts(series.get(formation, ()), rotation)

    def posteriors(self, arms: dict[str, ArmCounts]) -> dict[str, BetaPosterior]:
        policy = self.campaign.decision
        return {
            f: BetaPosterior.of(policy.prior, c.games, c.n, c.k, policy.mass)
            for f, c in arms.items()
        }

    def _validation_games(self, cluster: str, now: float) -> int:
        """Cluster validation: top every (team, formation) pair of a finished cluster up to
        per_team_min_games, so each team's own posteriors can be compared with the
        cluster's choice. Returns the validation games still to fold."""
        wanted = self.campaign.per_team_min_games
        folded = self.store.per_team_sums()
        flying = self.store.jobs.in_flight_by_team(cluster)
        flagged = self.store.jobs.flagged_pairings(cluster)
        fixed = self.campaign.games.seed_policy == SeedPolicy.FIXED
        pending = 0
        for opponent in self.campaign.opponents_of(cluster):
            for formation in (f.name for f in self.campaign.formations_of(cluster)):
                pairing = (formation, opponent.name)
                games = folded.get((cluster, opponent.name, formation), (0, 0, 0))[0]
                flight = flying.get(pairing, 0)
                if pairing in flagged:  # settled: its games fail; never issued again
                    pending += flight
                    continue
                for _ in range(max(0, wanted - games - flight)):
                    self.store.jobs.add_job(
                        cluster, formation, opponent.name, self.campaign.seed, fixed, now
                    )
                pending += max(0, wanted - games)
        return pending

    def cluster_finished(self, cluster: str) -> bool:
        """Its association is stored and its validation games (if any) are folded."""
        return cluster in self.associations and self.validation_pending.get(cluster, 0) == 0

    def _blocked(self, cluster: str) -> set[str]:
        """Formations whose every pairing in the cluster failed too often."""
        ours = self.campaign.formations_of(cluster)
        return {f.name for f in ours if not self._playable(cluster, f.name)}

    def _playable(self, cluster: str, formation: str) -> list[str]:
        """The cluster's opponents this formation's games do not fail against."""
        flagged = self.store.jobs.flagged_pairings(cluster)
        return [
            o.name
            for o in self.campaign.opponents_of(cluster)
            if (formation, o.name) not in flagged
        ]

    def _capacity(self, cluster: str, in_flight: dict[str, int]) -> int:
        """How many more games to queue for a cluster (top-two and balanced keep the queue
        short)."""
        open_clusters = [c for c in self.campaign.clusters if c not in self.associations]
        slots = max(self.workers.total_asked(), 1)
        target = math.ceil(1.5 * slots / max(len(open_clusters), 1)) + 1
        return max(0, target - sum(in_flight.values()))

    def _schedule(self, cluster: str, formations: tuple[str, ...], now: float) -> None:
        """Queue one game per entry; the cluster's opponents take turns, except those the
        formation's games fail against (a flagged pairing is never issued again)."""
        fixed = self.campaign.games.seed_policy == SeedPolicy.FIXED
        playable = {f: self._playable(cluster, f) for f in set(formations)}
        for formation in formations:
            opponents = playable[formation]
            if not opponents:  # blocked: the planner schedules it no more once it knows
                continue
            turn = self.store.jobs.next_opponent_index(cluster, formation)
            opponent = opponents[int(opponent_turn(turn, len(opponents)))]
            self.store.jobs.add_job(cluster, formation, opponent, self.campaign.seed, fixed, now)

    @property
    def finished(self) -> bool:
        return all(self.cluster_finished(c) for c in self.campaign.clusters)

    # -- leases ----------------------------------------------------------------------
    def lease_jobs(self, worker: str, slots: int, backends: list[str], now: float) -> list[Job]:
        """Up to `slots` queued jobs for `worker`, oldest first, each a new attempt; a
        worker of another backend, or asking for none, is noted and gets none."""
        playable = self.campaign.backend in backends and slots > 0
        jobs = self.leases.lease(worker, slots if playable else 0, now)
        if jobs is None:
            self.reject(Event.JOBS, f"worker {worker!r}: {self.workers.cap} workers are known", now)
            return []
        if playable and len(jobs) < slots:  # the planner may want more games queued
            self.dirty.update(c for c in self.campaign.clusters if c not in self.associations)
        return jobs

    def renew(self, worker: str, jobs: list[tuple[str, int]], now: float) -> int:
        return self.leases.renew(worker, jobs, now)

    def resume_leases(self, now: float) -> int:
        return self.leases.resume(now)

    def worker_lost(self, worker: str, now: float) -> list[str]:
        return self.leases.worker_lost(worker, now)

    def expire_leases(self, now: float, alive: set[str] | None = None) -> list[str]:
        return self.leases.expire(now, alive)

    def games_to_stop(self) -> list[tuple[str, int]]:
        return self.leases.to_stop()

    @property
    def reissued(self) -> int:
        return self.leases.reissued

    def unwanted(self, job: JobRow) -> bool:
        """Nobody needs this job's game any more: its cluster is associated, or its
        formation is retired there. With per-team validation every game of a pairing
        counts towards its team's own check, so then every game is still needed."""
        if self.campaign.per_team:
            return False
        if job.cluster in self.associations:
            return True
        plan = self.plans.get(job.cluster)
        return plan is not None and any(
            s.formation == job.formation and s.status == FormationState.RETIRED
            for s in plan.formations
        )

    # -- folding results -------------------------------------------------------------
    def reject(self, key: Event, reason: str, now: float) -> None:
        """Count one refused message; the store keeps it whole or in a summary row."""
        self.rejected += 1
        rows, kept = self.rejections.add(key, reason[:500], now)
        if rows:
            self.store.add_rejections(rows)
        if kept:
            log.info("coordinator: rejected a message on %s: %s", key, reason)

    def housekeeping(self, now: float, final: bool = False) -> bool:
        """Once a minute (and at the end): summary rows of refusals, stale worker records.
        Whether it ran now."""
        if not final and now - self.last_housekeeping < HOUSEKEEPING_S:
            return False
        self.last_housekeeping = now
        rows = self.rejections.flush() if final else self.rejections.roll(now)
        if rows:
            self.store.add_rejections(rows)
        self.workers.expire(now, self._unforgettable())
        return True

    def _unforgettable(self) -> set[str]:
        """Workers whose record stays: they hold a lease or a liveliness token."""
        return self.alive | self.store.jobs.lease_holders()

    def accept_result(self, result: Result, now: float) -> Ack:
        """The result desk's verdict on `result` (`ResultDesk.accept`)."""
        return self.results.accept(result, now)

    def undecodable_result(self, entry: object, reason: str, now: float) -> Ack | None:
        return self.results.undecodable(entry, reason, now)

    # -- progress --------------------------------------------------------------------
    def games_per_hour(self, now: float) -> float:
        return self.results.games_per_hour(now)

    def note_worker_state(self, status: WorkerStatus, now: float) -> None:
        """What a known worker says of itself (running, draining, stopped, its slots)."""
        record = self.workers.get(status.worker)
        if record is None and status.worker in self.alive:
            record = self.workers.note(status.worker, now, self._unforgettable)
        if record is not None:
            record.state = status.state
            record.reported = status.slots
