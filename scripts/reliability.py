"""Run the fault scenarios on namespace hosts and write their figures to docs/reliability.md.

    sudo /path/to/venv/bin/python scripts/reliability.py [--out docs/reliability.md]

Needs root (network namespaces). Each scenario in tests/test_netns.py appends one JSON
line of figures; this script runs them with pytest and turns the lines into a table.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = "tests/test_netns.py"
COLUMNS = (
    ("scenario", "scenario"),
    ("faults", "faults injected"),
    ("played", "games played"),
    ("folded", "games counted"),
    ("reissued_jobs", "jobs re-issued"),
    ("rejected", "messages rejected"),
    ("lost", "results lost"),
    ("doubled", "results doubled"),
    ("impossible", "impossible folds"),
    ("coordinator_restarts", "unplanned coordinator restarts"),
    ("ended", "campaign ended"),
)


def run(figures: Path) -> tuple[int, float, str]:
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", SCENARIOS],
        cwd=ROOT,
        env={**os.environ, "CORNERFARM_FIGURES": str(figures)},
        capture_output=True,
        text=True,
    )
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr
    return done.returncode, time.monotonic() - started, summary


def table(rows: list[dict]) -> str:
    head = "| " + " | ".join(title for _, title in COLUMNS) + " |"
    rule = "|" + "|".join("---" for _ in COLUMNS) + "|"
    body = ["| " + " | ".join(str(row.get(key, "")) for key, _ in COLUMNS) + " |" for row in rows]
    return "\n".join([head, rule, *body])


def details(rows: list[dict]) -> list[str]:
    known = {key for key, _ in COLUMNS} | {"kinds", "reissues", "spooled"}
    out = []
    for row in rows:
        extra = {k: v for k, v in row.items() if k not in known}
        if extra:
            text = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in extra.items())
            out.append(f"- {row['scenario']}: {text}.")
    return out


def kinds(rows: list[dict]) -> list[str]:
    for row in rows:
        if "kinds" in row:
            return [f"| {kind} | {count} |" for kind, count in row["kinds"].items()]
    return []


def document(rows: list[dict], seconds: float, outcome: str) -> str:
    zenoh_version = importlib.metadata.version("eclipse-zenoh")
    lines = [
        "# Reliability figures",
        "",
        "Produced by `scripts/reliability.py` (rerun it as root to refresh this page). Each",
        "scenario runs a real coordinator and real workers on hosts of their own: Linux",
        "network namespaces joined by veth pairs and a bridge, shared memory off, so every",
        "message crosses a link. `results lost`, `results doubled`, `impossible folds` and",
        "`unplanned coordinator restarts` must be 0, and every campaign must end.",
        "",
        f"Machine: {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"eclipse-zenoh {zenoh_version}. Pytest: {outcome}.",
        "",
        table(rows),
        "",
        "- *games played*: games workers finished with a result (their logs); *games",
        "  counted*: ledger entries. A played game that is not counted belongs to a job",
        "  that was re-issued, whose other attempt counted once.",
        "- *results lost*: played games neither counted nor re-issued, results left",
        "  unacknowledged in a spool, and finished jobs without a ledger entry.",
        "- *results doubled*: posterior games beyond the ledger, ledger entries no worker",
        "  played, and posteriors that differ from the ledger's sums.",
        "- *impossible folds*: ledger entries no game could have produced (more than the",
        "  job's corner kicks, k above n, outcome counts not adding up to n, k not the",
        "  successes among them).",
        "- *unplanned coordinator restarts*: coordinator starts in its log beyond the",
        "  scenario's own (the SIGKILL scenario plans two); a coordinator that exited",
        "  early would also fail the scenario, which checks its exit code.",
        "- *faults injected*: for the failing pairing, the failed game attempts.",
        *details(rows),
        "",
    ]
    mix = kinds(rows)
    if mix:
        lines += [
            "## The hostile mix (tests/hostile.py)",
            "",
            "| key:kind | messages |",
            "|---|---|",
            *mix,
            "",
            "Every message on the result and job keys that the coordinator refuses is",
            "answered with an error or a `rejected`/`duplicate` ack and counted; renewals",
            "and worker states are fire-and-forget and counted when they are refused.",
            "Kinds named `range-...` are range attacks: well-typed messages with a field at",
            "or past its bound (`common/messages.py`, `coordinator/admission.py`). The",
            "final table equals that of an undisturbed run of the same seeds.",
            "",
        ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "reliability.md")
    args = parser.parse_args()
    if os.geteuid() != 0:
        print("reliability.py: network namespaces need root", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as scratch:
        figures = Path(scratch) / "figures.jsonl"
        code, seconds, outcome = run(figures)
        rows = (
            [json.loads(line) for line in figures.read_text().splitlines()]
            if (figures.exists())
            else []
        )
    if not rows:
        print(f"reliability.py: no scenario ran ({outcome})", file=sys.stderr)
        return 1
    args.out.write_text(document(rows, seconds, outcome))
    print(f"{outcome}; figures in {args.out}")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
