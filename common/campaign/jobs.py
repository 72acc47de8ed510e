"""The job specification: what one game of a campaign is, as the wire `Job` says it.

The coordinator sends these; a worker's pre-flight builds the same for every formation
and opponent before it takes any job, so both sides read a job one way.
"""

from __future__ import annotations

from cornerfarm.common.campaign.backends import spec_of
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.messages import NO_TOKEN, Job
from cornerfarm.common.situations import pairing_cluster


def job_for(
    campaign: Campaign,
    job_id: str,
    attempt: int,
    cluster: str,
    formation: str,
    opponent: str,
    seed: int,
    lease_token: str = NO_TOKEN,
) -> Job:
    """The wire Job for one game: the campaign's launch specs and backend settings, and
    the secret of the attempt it is leased as (none for a probe or a comparison)."""
    ours = campaign.formation(formation)
    theirs = campaign.opponent(opponent)
    plan = campaign.situation_of(cluster)
    params = spec_of(campaign.backend).job_params(
        campaign.backend_params, theirs.rates_in(plan.situation), formation
    )
    return Job(
        job_id=job_id,
        attempt=attempt,
        lease_token=lease_token,
        campaign=campaign.name,
        cluster=cluster,
        formation=formation,
        opponent=opponent,
        seed=seed,
        corner_kicks=campaign.games.corner_kicks,
        success=list(plan.success),
        backend=campaign.backend,
        lease_s=campaign.bus.job_lease_s,
        formation_spec=dict(ours.spec),
        opponent_spec=dict(theirs.spec),
        params=params,
        situation=plan.situation,
        spots=[tuple(spot) for spot in plan.spots],
    )


def probe_jobs(campaign: Campaign) -> list[Job]:
    """In each situation, one job per formation and per opponent: what a worker checks
    before taking any."""
    jobs: list[Job] = []
    for plan in campaign.situations:
        ours = [f.name for f in campaign.formations if f.plays(plan.situation)]
        theirs = campaign.opponents
        pairs = [(f, theirs[0]) for f in ours] + [(ours[0], o) for o in theirs[1:]]
        for f, o in pairs:
            key = pairing_cluster(plan.situation, o.cluster_in(plan.situation))
            jobs.append(job_for(campaign, f"probe{len(jobs)}", 0, key, f, o.name, 0))
    return jobs


def mismatch(campaign: Campaign, job: Job) -> str | None:
    """Why `job` is not a game of `campaign` as this side read it, or None when it is: a
    worker started with the campaign file plays only the launch commands and settings
    written there, whoever answered its request."""
    if job.campaign != campaign.name:
        return f"campaign {job.campaign!r} is not {campaign.name!r}"
    if job.formation not in {f.name for f in campaign.formations}:
        return f"no formation {job.formation!r} in it"
    if job.opponent not in {o.name for o in campaign.opponents}:
        return f"no opponent {job.opponent!r} in it"
    if job.cluster not in campaign.clusters:
        return f"no cluster {job.cluster!r} in it"
    if campaign.formation(job.formation) not in campaign.formations_of(job.cluster):
        return f"formation {job.formation!r} does not play in {job.cluster!r}"
    if campaign.opponent(job.opponent) not in campaign.opponents_of(job.cluster):
        return f"opponent {job.opponent!r} is not in {job.cluster!r}"
    own = job_for(
        campaign, job.job_id, job.attempt, job.cluster, job.formation, job.opponent, job.seed
    )
    for name in MATCHED_FIELDS:
        if getattr(job, name) != getattr(own, name):
            return f"its field {name!r} differs from the campaign file's"
    return None


MATCHED_FIELDS = (
    "situation",
    "spots",
    "corner_kicks",
    "success",
    "backend",
    "formation_spec",
    "opponent_spec",
    "params",
)
"""The fields of a Job that the campaign file decides (besides its names)."""
