"""What a game backend is: something that plays one job's game and reports its corners.

A backend runs inside a game process of its own (never in the bus process), so it may
block and burn CPU. It raises GameFailedError for a game that ran but must not count,
BackendError for one it could not run; the worker turns both into a failed Result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from cornerfarm.common.campaign.model import Backend, Campaign
from cornerfarm.common.messages import Job


@dataclass(frozen=True)
class GameOutcome:
    """The corners of one valid game: n staged and resolved, k successes among them."""

    n: int
    k: int
    outcomes: dict[str, int]
    """Count per outcome name (goal, shot_on_target, captured, out, foul, offside, timeout)."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """Backend version, what the game was played with (`pins`), cycles, times."""


class GameBackend(Protocol):
    """A way to play corner-kick-only games."""

    name: Backend

    def version(self) -> str:
        """The version of what actually plays (e.g. rcssserver's), for provenance."""
        ...

    def missing(self, params: dict[str, Any]) -> list[str]:
        """What this machine lacks to run games with these settings; empty when ready."""
        ...

    def auto_slots(self, campaign: Campaign | None) -> int:
        """How many of its games this machine plays at once for `--slots auto` (the worker
        takes the fewest over its backends); logs what the figure comes from."""
        ...

    def pins(self, job: Job) -> dict[str, str]:
        """What a game of `job` played here is played with, item -> value
        (`common/campaign/pins.py`): what its result's provenance reports as `pins`."""
        ...

    def play(self, job: Job, workdir: Path) -> GameOutcome:
        """Play the job's game in `workdir` (the job's own scratch directory, which the
        backend creates if it writes anything)."""
        ...
