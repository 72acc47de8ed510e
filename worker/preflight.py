"""A worker's start-up check: it takes no job it cannot run."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from cornerfarm.common.campaign.jobs import probe_jobs
from cornerfarm.common.errors import BackendError
from cornerfarm.worker.backends import load_backend

if TYPE_CHECKING:
    from cornerfarm.common.campaign.model import Campaign


def preflight(backends: list[str], campaign: Campaign | None = None) -> None:
    """Raise BackendError listing everything this machine lacks for these backends.

    With the campaign (`cornerfarm worker --campaign FILE`), also every formation and
    opponent launch it names: programs, formation files, placeholders.
    """
    problems: list[str] = []
    for name in backends:
        backend = load_backend(name)
        params = campaign.backend_params if campaign and campaign.backend == name else {}
        problems += [f"backend {name}: {item}" for item in backend.missing(params)]
        check_job = getattr(backend, "check_job", None)
        if campaign is not None and campaign.backend == name and check_job is not None:
            for job in probe_jobs(campaign):
                for item in check_job(job):
                    line = f"backend {name}: {item}"
                    if line not in problems:
                        problems.append(line)
    if problems:
        lacking = sorted({line.split(":", 1)[0].removeprefix("backend ") for line in problems})
        able = [name for name in backends if name not in lacking]
        hint = (
            f"\n(without {' and '.join('--backend ' + n for n in lacking)}, it plays "
            f"{', '.join(able)} games)"
            if able
            else ""
        )
        raise BackendError(
            f"this machine cannot run {', '.join(lacking)} games:\n  "
            + "\n  ".join(by_variable(problems))
            + hint
        )


UNSET = re.compile(r"^(backend \S+): (.+): (environment variable (\S+) is not set \(export it\))$")
SHOWN = 3
"""Places named for an unset variable before "and N more"."""


def by_variable(problems: list[str]) -> list[str]:
    """The problems, each unset environment variable said once with where it is used
    (one variable unset is one thing to fix, however many entries name it)."""
    lines: list[str] = []
    places: dict[str, list[str]] = {}
    """An unset variable's line -> the entries that name it."""
    for line in problems:
        match = UNSET.match(line)
        if match is None:
            lines.append(line)
            continue
        backend, where, unset, _ = match.groups()
        key = f"{backend}: {unset}"
        if key not in places:
            places[key] = []
            lines.append(key)
        places[key].append(where.split(":", 1)[0].strip("'"))
    out = []
    for line in lines:
        where = places.get(line)
        if where is None:
            out.append(line)
            continue
        more = f", and {len(where) - SHOWN} more" if len(where) > SHOWN else ""
        out.append(f"{line}: used by {', '.join(where[:SHOWN])}{more}")
    return out
