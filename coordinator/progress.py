"""The progress topics: the engine's state as the messages monitors read
(`common/progress.py` declares them).

Views only: nothing here changes the engine. The coordinator's node publishes them on
`cornerfarm/progress/...`; `monitor`, the dashboard and `table --connect` read them.
"""

from __future__ import annotations

from cornerfarm.common import progress as topics
from cornerfarm.common.keys import Keys
from cornerfarm.common.stats.beta import BetaPosterior
from cornerfarm.coordinator.engine import Engine
from cornerfarm.coordinator.schema import JobState


def summary(engine: Engine, now: float, workers: int) -> dict[str, object]:
    """The campaign as a whole: games, workers, throughput and time left."""
    states = engine.store.jobs.counts_by_state()
    rate = engine.games_per_hour(now)
    budget_left = sum(
        max(0, engine.campaign.decision.max_games - engine.plans[c].spent)
        for c in engine.campaign.clusters
        if c in engine.plans and c not in engine.associations
    )
    pending = states.get(JobState.QUEUED, 0) + states.get(JobState.LEASED, 0)
    eta_games, eta_note = games_left(engine, pending)
    return topics.to_json_body(
        topics.Summary(
            campaign=engine.campaign.name,
            games_done=states.get(JobState.DONE, 0),
            running=states.get(JobState.LEASED, 0),
            queued=states.get(JobState.QUEUED, 0),
            failed=len(engine.store.flagged()),
            rejected=engine.rejected,
            reissued=engine.reissued,
            workers=workers,
            slots=engine.workers.total_slots(),
            games_per_hour=round(rate, 1),
            eta_s=round(3600.0 * eta_games / rate, 1)
            if rate > 0 and eta_games is not None
            else None,
            eta_note=eta_note if rate > 0 else "no games folded yet",
            # The worst case: every budget spent, and never less than what is queued.
            eta_budget_s=round(3600.0 * max(budget_left, pending) / rate, 1) if rate > 0 else None,
            clusters_finished=sum(
                1 for c in engine.campaign.clusters if engine.cluster_finished(c)
            ),
            clusters_decided=len(engine.associations),
            clusters=len(engine.campaign.clusters),
            odd_workers=sorted({flag.worker for flag in engine.odd.flags}),
            finished=engine.finished,
            at=now,
        )
    )


def games_left(engine: Engine, pending: int) -> tuple[int | None, str]:
    """Games the campaign will still play, as far as what it has decided tells (a
    heuristic): the games queued and running, and, for each open cluster, what the
    decided ones took on average beyond what it has spent. None, and why, before any
    cluster is decided: then nothing tells how long a cluster takes."""
    decided = [a.games for a in engine.associations.values()]
    if not decided:
        return None, "too little evidence: no cluster decided yet (worst case: eta_budget_s)"
    typical = sum(decided) / len(decided)
    open_ = [c for c in engine.campaign.clusters if c not in engine.associations]
    spent = sum(max(0.0, typical - (engine.plans[c].spent if c in engine.plans else 0))
                for c in open_)  # fmt: skip
    validation = sum(engine.validation_pending.values())
    return round(pending + spent + validation), (
        f"queued and running games, and {typical:.0f} games for each open cluster (what "
        f"the {len(decided)} decided took on average)"
    )


def summary_line(body: dict[str, object]) -> str:
    """The summary as the coordinator's once-a-minute log line."""
    return (
        f"campaign {body['campaign']}: {body['games_done']} games folded "
        f"({body['games_per_hour']:.0f}/h), {body['clusters_decided']} of {body['clusters']} "
        f"clusters decided ({body['clusters_finished']} with their validation games), "
        f"{body['workers']} workers up, {body['running']} games leased, "
        f"{body['queued']} queued"
    )


def cluster_progress(engine: Engine, cluster: str) -> dict[str, object]:
    """The cluster's formations as folded now (the plan may be a little older)."""
    plan = engine.plans[cluster]
    policy = engine.campaign.decision
    stored = engine.associations.get(cluster)
    counts = engine.store.posteriors(cluster)
    formations = []
    for f in plan.formations:
        games, n, k = counts[(cluster, f.formation)]
        posterior = BetaPosterior.of(policy.prior, games, n, k, policy.mass)
        formations.append(
            topics.FormationProgress(formation=f.formation, status=f.status, **posterior.to_json())
        )
    return topics.to_json_body(
        topics.ClusterProgress(
            cluster=cluster,
            finished=engine.cluster_finished(cluster),
            validation_pending=engine.validation_pending.get(cluster, 0),
            formations=formations,
            decided=[
                topics.DecidedPair(
                    better=d.better, worse=d.worse, verdict=d.verdict, detail=d.detail
                )
                for d in plan.decided
            ],
            association=None
            if stored is None
            else topics.AssociationView(
                formation=stored.formation,
                mean=stored.mean,
                hdi=list(stored.hdi),
                ratio=stored.ratio,
                games=stored.games,
                reason=stored.reason,
            ),
        )
    )


def worker_progress(engine: Engine, worker: str, alive: bool, now: float) -> dict[str, object]:
    """One worker: what it says of itself and what the coordinator leased to it."""
    running = [j.job_id for j in engine.store.jobs.leased_to(worker)]
    record = engine.workers.get(worker)
    done, set_plays = engine.workers.folded.get(worker, (0, 0))
    per_hour, per_minute = engine.workers.rate(worker, now)
    return topics.to_json_body(
        topics.WorkerProgress(
            worker=worker,
            alive=alive,
            state=None if record is None else record.state,
            slots=0 if record is None else record.slots,
            running=running,
            done=done,
            corners=set_plays,
            games_per_hour=round(per_hour, 1),
            set_plays_per_minute=round(per_minute, 1),
            last_seen_s=None if record is None else round(max(now - record.seen, 0.0), 1),
            odd=[topics.OddFlag(**flag.to_json()) for flag in engine.odd.of_worker(worker)],
            refused=engine.gate.refusal(worker),
        )
    )


def items(engine: Engine, keys: Keys, now: float) -> list[tuple[str, dict[str, object]]]:
    """Every progress topic's key and body: the summary, each planned cluster, each
    worker that is up or has a record."""
    alive = engine.alive
    out: list[tuple[str, dict[str, object]]] = [
        (keys.progress_summary, summary(engine, now, len(alive)))
    ]
    for cluster in engine.campaign.clusters:
        if cluster in engine.plans:
            out.append((keys.progress_cluster(cluster), cluster_progress(engine, cluster)))
    for worker in sorted(alive | set(engine.workers)):
        out.append(
            (keys.progress_worker(worker), worker_progress(engine, worker, worker in alive, now))
        )
    return out
