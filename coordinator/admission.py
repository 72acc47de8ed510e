"""What the coordinator admits from the bus: bounds that well-typed messages must keep.

Decoding (`common/messages.py`) checks types; these check values against what the
coordinator knows: what any real worker sends, and the job a result is for. A message
outside them is refused and counted, never folded.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from cornerfarm.common.errors import DecodeError
from cornerfarm.common.messages import JobRequest, Result

MAX_REQUEST_SLOTS = 4096
"""No worker asks for more jobs at once (slots plus prefetch)."""
MAX_REQUEST_RESULTS = 1024
"""Results one job request may carry (a worker sends at most 64)."""
MAX_REQUEST_BACKENDS = 16
MAX_PROVENANCE_BYTES = 64 * 1024
"""A result's provenance as stored (JSON): a real game's is about 5 KiB."""


def check_request(request: JobRequest) -> None:
    """Bounds of a decoded job request, against what any real worker sends."""
    if not 0 <= request.slots <= MAX_REQUEST_SLOTS:
        raise DecodeError(f"job-request slots must be 0..{MAX_REQUEST_SLOTS}, got {request.slots}")
    if len(request.results) > MAX_REQUEST_RESULTS:
        raise DecodeError(
            f"job-request carries {len(request.results)} results (at most {MAX_REQUEST_RESULTS})"
        )
    if len(request.backends) > MAX_REQUEST_BACKENDS:
        raise DecodeError(
            f"job-request names {len(request.backends)} backends (at most {MAX_REQUEST_BACKENDS})"
        )


@dataclass(frozen=True)
class Refusal:
    reason: str


def checked_provenance(result: Result, corner_kicks: int) -> str | Refusal:
    """The result's provenance as the JSON the ledger stores, or why it cannot be folded.

    Its counts must be possible for the job: at most the job's corner kicks, successes
    among them, outcome counts non-negative and no more than the corner kicks; its
    provenance must be JSON of a bounded size.
    """
    n, k = result.n, result.k
    if not 0 <= n <= corner_kicks:
        return Refusal(f"impossible counts n={n}: the job stages {corner_kicks} corner kicks")
    if not 0 <= k <= n:
        return Refusal(f"impossible counts n={n}, k={k}")
    counts = list(result.outcomes.values())
    if any(c < 0 for c in counts) or sum(counts) > n:
        return Refusal(f"impossible outcome counts {result.outcomes} for n={n}")
    try:
        text = json.dumps(result.provenance, allow_nan=False)
    except (TypeError, ValueError) as exc:
        return Refusal(f"provenance is not plain JSON: {exc}")
    if len(text) > MAX_PROVENANCE_BYTES:
        return Refusal(f"provenance of {len(text)} bytes (at most {MAX_PROVENANCE_BYTES})")
    return text
