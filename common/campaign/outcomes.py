"""The outcome names of a campaign's games, from its backend: what `games.success` may name,
and what the outcome counts of a folded result may hold."""

from __future__ import annotations

from cornerfarm.common.campaign import rcss_spec
from cornerfarm.common.campaign.model import Backend

SYNTHETIC_FAILURES = ("captured", "missed", "other")
"""A synthetic corner that is not a success ends as the first of these not in success."""


def outcome_names(backend: Backend | None, success: tuple[str, ...]) -> frozenset[str] | None:
    """The outcomes a game of `backend` can report, or None for a backend that does not
    declare them (any name then)."""
    if backend == Backend.RCSS:
        return frozenset(rcss_spec.OUTCOMES)
    if backend == Backend.SYNTHETIC:
        return frozenset(success) | frozenset(SYNTHETIC_FAILURES)
    return None
