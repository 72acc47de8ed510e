"""What a campaign's database is bound to: everything that changes what is decided or
what a game is, so that a resume with a changed campaign is refused, change by change.

The body is a flat mapping from a key path (`decision.rope`, `opponents.a1.true_rates`)
to a JSON value; the fingerprint is a hash of it. The store keeps both, so a refusal can
name each changed key with its old and new value. The bus, the store path and the
description are left out: they change where a campaign runs, not what it finds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from cornerfarm.common.campaign.model import Campaign

MISSING = "(absent)"
LEGACY_VALUES = {
    "decision.tie_break": "variance",
    "decision.threshold": "heuristic",
    "decision.unit": "kick",
}
"""Settings added after databases of schema 2 were written, at the value that does what
those databases did: left out of the body at that value, so such a database resumes."""


def fingerprint_body(campaign: Campaign) -> dict[str, Any]:
    """The campaign's decisive settings, as key path -> JSON value."""
    body: dict[str, Any] = {
        "campaign": campaign.name,
        "seed": campaign.seed,
        "backend.name": campaign.backend,
        "backend.params": campaign.backend_params,
        "per_team": campaign.per_team,
        "per_team.min_games": campaign.per_team_min_games,
    }
    body.update(
        {
            f"games.{f.name}": getattr(campaign.games, f.name)
            for f in dataclasses.fields(campaign.games)
        }
    )
    body.update(
        {
            f"decision.{f.name}": getattr(campaign.decision, f.name)
            for f in dataclasses.fields(campaign.decision)
        }
    )
    body["formations"] = [f.name for f in campaign.formations]
    for f in campaign.formations:
        body[f"formations.{f.name}"] = f.spec
    body["opponents"] = [o.name for o in campaign.opponents]
    for o in campaign.opponents:
        body[f"opponents.{o.name}.cluster"] = o.cluster
        body[f"opponents.{o.name}"] = o.spec
        if o.true_rates:
            body[f"opponents.{o.name}.true_rates"] = o.true_rates
        if o.clusters:
            body[f"opponents.{o.name}.clusters"] = o.clusters
        if o.situation_rates:
            body[f"opponents.{o.name}.true_rates"] = o.situation_rates
    for f in campaign.formations:
        if f.situations:
            body[f"formations.{f.name}.situations"] = list(f.situations)
    if not campaign.corners_only or campaign.situations[0].success != campaign.games.success:
        body["situations"] = [dataclasses.asdict(s) for s in campaign.situations]
    if campaign.decision.rule != "glr":  # the threshold decides nothing under the paper rule
        del body["decision.threshold"]
    # Through JSON once, so that tuples, enums and lists compare as the store keeps them.
    body = json.loads(json.dumps(body, sort_keys=True))
    return {k: v for k, v in body.items() if LEGACY_VALUES.get(k, MISSING) != v}


def digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def legacy_digest(campaign: Campaign) -> str:
    """The fingerprint of databases of schema 1, which covered less (see `store.upgrade`)."""
    body = {
        "name": campaign.name,
        "seed": campaign.seed,
        "formations": [f.name for f in campaign.formations],
        "opponents": [[o.name, o.cluster] for o in campaign.opponents],
        "games": [campaign.games.corner_kicks, list(campaign.games.success)],
        "backend": campaign.backend,
    }
    return digest(body)


def changes(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Each key whose value differs, as 'key: old -> new', in key order."""
    out = []
    for key in sorted(old.keys() | new.keys()):
        before, after = old.get(key, MISSING), new.get(key, MISSING)
        if before != after:
            out.append(f"{key}: {_show(before)} -> {_show(after)}")
    return out


def _show(value: Any) -> str:
    text = value if value == MISSING else json.dumps(value, sort_keys=True)
    return text if len(text) <= 200 else text[:197] + "..."
