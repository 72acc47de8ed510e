"""A worker's start-up check: it takes no job it cannot run."""

from __future__ import annotations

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
            + "\n  ".join(problems)
            + hint
        )
