"""The synthetic backend's settings: what its params and its teams' entries may hold.

Like `rcss_spec`, each backend declares its settings so that the campaign loader can
name a typo (`duraton_s`) or a wrong type (`duration_s: fast`) at load time instead of
a game failing, or silently ignoring it, later.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from cornerfarm.common.campaign import pins
from cornerfarm.common.campaign.rcss_spec import TEAM_KEYS
from cornerfarm.common.campaign.spec import BackendSpec, unknown_kind

SYNTHETIC_FAILURES = ("captured", "missed", "other")
"""A synthetic corner that is not a success ends as the first of these not in success."""
PARAM_KEYS = {"duration_s", "fail_rate", "dispersion"}
MAX_DISPERSION = 36.0
"""A game's variance at most this many times the binomial's (all its kicks alike at 37)."""
FORMATION_KEYS = set(TEAM_KEYS) - {"cluster"}
"""A formation entry may carry what the Selector prints (formation_dir, ...)."""
OPPONENT_KEYS = set(TEAM_KEYS) | {"fail_rate"}
"""(true_rates are the loader's own key, read before the entry comes here.)"""


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _unknown(where: str, spec: dict[str, Any], known: set[str]) -> list[str]:
    return [
        f"{where}: unknown key {key!r}; known: {', '.join(sorted(known))}"
        for key in spec
        if key not in known
    ]


def _fail_rate(where: str, spec: dict[str, Any]) -> list[str]:
    value = spec.get("fail_rate", 0.0)
    if not _number(value) or not 0.0 <= value <= 1.0:
        return [f"{where}.fail_rate: expected a number in [0, 1], got {value!r}"]
    return []


def check_spec(kind: str, spec: dict[str, Any]) -> list[str]:
    """Problems with one campaign entry of synthetic games (`BackendSpec.check`)."""
    if kind == "params":
        problems = _unknown("backend.params", spec, PARAM_KEYS)
        duration = spec.get("duration_s", 0.0)
        if not _number(duration) or duration < 0:
            problems.append(f"backend.params.duration_s: expected seconds >= 0, got {duration!r}")
        dispersion = spec.get("dispersion", 1.0)
        if not _number(dispersion) or not 1.0 <= dispersion <= MAX_DISPERSION:
            problems.append(
                f"backend.params.dispersion: expected a number from 1 (binomial games) to "
                f"{MAX_DISPERSION:g}, got {dispersion!r}"
            )
        return problems + _fail_rate("backend.params", spec)
    if kind == "formation":
        return _unknown("formation", spec, FORMATION_KEYS)
    if kind == "opponent":
        return _unknown("opponent", spec, OPPONENT_KEYS) + _fail_rate("opponent", spec)
    return unknown_kind(kind)


def _job_params(
    params: Mapping[str, Any], true_rates: Mapping[str, float], formation: str
) -> dict[str, Any]:
    return {**params, "true_rate": true_rates[formation]}


def _independent(params: Mapping[str, Any]) -> bool:
    dispersion = params.get("dispersion", 1.0)
    return not (isinstance(dispersion, int | float) and dispersion > 1.0)


def _known(formations: Iterable[str], opponents: Iterable[str]) -> set[str]:
    return {pins.SYNTHETIC}


SPEC = BackendSpec(
    check=check_spec,
    outcomes=lambda success: frozenset(success) | frozenset(SYNTHETIC_FAILURES),
    pin_items=lambda formation, opponent: (pins.SYNTHETIC,),
    known_pins=_known,
    job_params=_job_params,
    needs_true_rates=True,
    kicks_independent=_independent,
)
