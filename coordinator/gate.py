"""Who may still play a campaign, and with what: the pins a result must match, the
workers shut out for playing with something else, and those excluded by hand.

The engine holds one Gate and asks it before folding a result and before leasing games.
Its pins live in the store (`coordinator/pintable.py`), so a check and what it learns are
undone with the rest of a refused message's writes.
"""

from __future__ import annotations

import logging

from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.backends import spec_of
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.messages import Result, cut
from cornerfarm.coordinator.store import JobRow, Store
from cornerfarm.coordinator.workers import ShutOut

log = logging.getLogger("cornerfarm.coordinator.engine")


class Gate:
    def __init__(self, campaign: Campaign, store: Store) -> None:
        self.campaign = campaign
        self.store = store
        self.excluded = store.excluded_workers()
        """Workers whose results were taken out (`cornerfarm exclude-worker`)."""
        self.shut_out = ShutOut()
        """Workers that played with other programs than the campaign pins."""

    def pin_campaign(self, now: float) -> None:
        """The campaign's own pins go into the store, over any learnt from results."""
        for item, learnt, pinned in self.store.pins.pin_campaign(self.campaign.pins, now):
            log.warning(
                "coordinator: pin %s: the campaign pins %r over %r, learnt from earlier "
                "results (those stay folded; `cornerfarm exclude-worker` takes a worker's out)",
                item,
                pinned,
                learnt,
            )

    def programs(self, job: JobRow, result: Result, now: float) -> str | None:
        """Why the result was not played with what the campaign pins (every differing item
        with both values), or None; items nothing pins yet are pinned by it. A
        provenance whose pins cannot be read raises ValueError with the reason."""
        wanted = spec_of(self.campaign.backend).pin_items(job.formation, job.opponent)
        reported = pins.reported(result.provenance)
        if isinstance(reported, str):
            raise ValueError(reported)
        differences, learnt = pins.compare(self.store.pins.get(wanted), reported, wanted)
        if differences:
            return cut("; ".join(d.reason for d in differences))
        if learnt:
            self.store.pins.learn(learnt, result.worker, job.job_id, now)
        return None

    def shut(self, worker: str, reason: str) -> None:
        self.shut_out.add(worker, reason)

    def refusal(self, worker: str) -> str:
        """Why `worker` gets no games of this campaign, or "" when it gets them."""
        if worker in self.excluded:
            return f"worker {worker} is excluded from campaign {self.campaign.name!r}"
        why = self.shut_out.get(worker)
        if why is not None:
            return f"its games are played with other programs than the campaign pins: {why}"
        return ""
