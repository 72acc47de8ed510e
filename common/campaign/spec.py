"""What a backend declares about a campaign's games (`BackendSpec`): the settings it
takes, the outcomes its games report, what its results are pinned by, what a job
carries for it, and whether its games' kicks are independent draws.

Each backend's declaration is its own module's `SPEC` (`synthetic_spec.py`,
`rcss_spec.py`); `backends.spec_of` finds it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

ENTRY_KINDS = ("params", "formation", "opponent")
"""The campaign entries a backend checks: its params, each formation's, each opponent's."""


def unknown_kind(kind: str) -> list[str]:
    """The problem of a check asked about an entry kind that is not one of ENTRY_KINDS."""
    return [f"unknown kind {kind!r}: expected params, formation or opponent"]


@dataclass(frozen=True)
class BackendSpec:
    check: Callable[[str, dict[str, Any]], list[str]]
    """Problems with one campaign entry: kind 'params', 'formation' or 'opponent'."""
    outcomes: Callable[[tuple[str, ...]], frozenset[str]]
    """The outcome names its games can report, given the campaign's success names."""
    pin_items: Callable[[str, str], tuple[str, ...]]
    """The items a result of (formation, opponent) reports (`pins.py`)."""
    known_pins: Callable[[Iterable[str], Iterable[str]], set[str]]
    """Every item a campaign of these formations and opponents can pin."""
    job_params: Callable[[Mapping[str, Any], Mapping[str, float], str], dict[str, Any]]
    """A job's params: the campaign's, and what the game needs of (opponent's true
    rates, formation)."""
    needs_true_rates: bool
    """Whether every opponent entry gives its true rate against each formation."""
    kicks_independent: Callable[[Mapping[str, Any]], bool]
    """Whether its games' corner kicks are independent draws, given its params (the
    default unit of the odds rule's evidence follows from it)."""
