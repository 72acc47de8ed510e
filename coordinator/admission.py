"""What the coordinator admits from the bus beyond the wire's own bounds.

Decoding (`common/messages.py`) checks every field's type and bounds; what is checked
here needs the job a result is for (its corner kicks) or the store (JSON it can keep).
A result outside them is refused with a final status and counted, never folded.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from cornerfarm.common import messages as wire
from cornerfarm.common.errors import DecodeError
from cornerfarm.common.messages import Result

MAX_PROVENANCE_BYTES = 512 * 1024
"""A result's provenance as stored (JSON): a real game's is about 5 KiB, plus about 22
bytes per corner kick (220 KiB at the wire's 10,000)."""


@dataclass(frozen=True)
class Refusal:
    reason: str


def checked_provenance(
    result: Result,
    corner_kicks: int,
    success: tuple[str, ...],
    outcomes_known: frozenset[str] | None = None,
) -> str | Refusal:
    """The result's provenance as the JSON the ledger stores, or why it cannot be folded.

    Its counts must be possible for the job: at most the job's corner kicks, every kick
    given one outcome (the outcome counts sum to n), and the successes exactly the kicks
    whose outcome the campaign calls a success, each outcome one its backend reports
    (`outcomes_known`; None: any). Its provenance must be JSON of a bounded size.
    """
    n, k = result.n, result.k
    if not 0 <= n <= corner_kicks:
        return Refusal(f"impossible counts n={n}: the job stages {corner_kicks} corner kicks")
    if not 0 <= k <= n:
        return Refusal(f"impossible counts n={n}, k={k}")
    outcomes = result.outcomes
    if any(c < 0 for c in outcomes.values()) or sum(outcomes.values()) != n:
        return Refusal(f"outcome counts {outcomes} do not add up to n={n}")
    if outcomes_known is not None and not outcomes_known.issuperset(outcomes):
        strange = sorted(set(outcomes) - outcomes_known)
        return Refusal(f"outcomes {strange} are not outcomes of the campaign's backend")
    successes = sum(outcomes.get(name, 0) for name in set(success))
    if successes != k:
        return Refusal(f"k={k}, but the outcomes {outcomes} hold {successes} successes")
    try:
        text = json.dumps(result.provenance, allow_nan=False)
    except (TypeError, ValueError) as exc:
        return Refusal(f"provenance is not plain JSON: {exc}")
    if len(text) > MAX_PROVENANCE_BYTES:
        return Refusal(f"provenance of {len(text)} bytes (at most {MAX_PROVENANCE_BYTES})")
    return text


def final_refusal(entry: Any, reason: str) -> wire.Ack | None:
    """A final REJECTED ack for a result entry that could not be decoded, when it names
    a job and attempt that an ack can carry; else None (no worker could have sent it).
    A result of another schema version is not refused for good: the worker keeps it for
    a coordinator of its own version."""
    if not isinstance(entry, dict) or entry.get("schema", wire.SCHEMA) != wire.SCHEMA:
        return None
    try:
        return wire.ack_from_dict(
            {
                "job_id": entry.get("job_id"),
                "attempt": entry.get("attempt"),
                "status": wire.AckStatus.REJECTED,
                "reason": wire.cut(reason),
            }
        )
    except DecodeError:
        return None
