"""Does a quicker `captured` verdict change the corners? Every corner judged under each rule.

A corner ends `captured` once a defender has touched the ball and `capture_grace` (10)
cycles pass without a goal: the wait catches deflected goals and rebounds, and it is
most of what a captured corner spends after the kick. Two ways to end sooner: a shorter
grace, or `capture_distance` (the ball this far from the goal's centre after the touch
ends the corner at once). For each pairing this benchmark:

1. plays the games with the default rules, recording each trainer's transcript;
2. replays every transcript under each variant (the default must give the live
   verdicts): the very same corners judged by each rule, so every corner whose outcome
   a variant changes is counted (a paired comparison, exact for these corners), with
   the cycles each rule would have spent from staging to the verdict;
3. plays the same seeds live with `--live KEY=VALUE` (`capture_distance=20` by
   default), submitted alternately with the default's games, two at a time, for the
   corners per CPU-minute side by side and the chi-square test of equal outcome
   distributions (as `bench_setting.py` does).

Games per pairing are `bench_setting.py`'s: 80% power to detect a 5-point change of the
success rate at the 5% level. Needs rcssserver and helios-base, found as the tests find
them:

    CORNERFARM_RCSSSERVER=... CORNERFARM_HELIOS_DIR=... python benchmarks/bench_capture.py
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import fields
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_setting import (
    CORNERS,
    PAIRINGS,
    corners_needed,
    cost,
    outcome_test,
    play_arms,
    summary,
)

from cornerfarm.worker.rcss.outcomes import OUTCOMES, Rules
from cornerfarm.worker.rcss.trainer import replay
from tests import rcsskit

VARIANTS: dict[str, dict[str, float]] = {
    "default (grace 10)": {},
    "capture_grace 5": {"capture_grace": 5},
    "capture_grace 2": {"capture_grace": 2},
    "capture_grace 0": {"capture_grace": 0},
    "capture_distance 15": {"capture_distance": 15.0},
    "capture_distance 20": {"capture_distance": 20.0},
    "capture_distance 25": {"capture_distance": 25.0},
}


def transcript(workdir: Path) -> list[str]:
    """The recorded transcript of the game played in `workdir` (its last attempt)."""
    logs = sorted(workdir.rglob("trainer.log"))
    if not logs:
        raise SystemExit(f"no trainer.log under {workdir}: the game kept no transcript")
    return logs[-1].read_text(encoding="utf-8").splitlines()


def judged(lines: list[str], rules: dict[str, float]) -> list[tuple[str, int]]:
    """(outcome, cycles from staging to verdict) of every counted corner under `rules`."""
    verdicts = replay(lines, Rules(attackers="Attack", **rules))  # type: ignore[arg-type]
    return [(v.outcome, v.end_step - v.staged_step) for v in verdicts if v.outcome in OUTCOMES]


def live_rule(text: str) -> dict[str, float]:
    key, _, value = text.partition("=")
    if key not in {f.name for f in fields(Rules)} or not value:
        raise argparse.ArgumentTypeError(f"expected a rule as KEY=VALUE, got {text!r}")
    return {key: float(value)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at-once", type=int, default=2)
    parser.add_argument(
        "--live", type=live_rule, default={"capture_distance": 20.0}, metavar="KEY=VALUE"
    )
    parser.add_argument("--games", type=int, help="games per pairing (default: for 80%% power)")
    args = parser.parse_args()
    if rcsskit.find_rcss()[0] is None:
        print(f"skipped: {rcsskit.find_rcss()[1]}")
        return 0
    live_name = ", ".join(f"{k} {v:g}" for k, v in args.live.items())
    started = time.monotonic()
    with (
        tempfile.TemporaryDirectory(prefix="bench-capture-") as tmp,
        ProcessPoolExecutor(args.at_once) as pool,
    ):
        for name, (formation, defence, rate) in PAIRINGS.items():
            games = args.games or math.ceil(corners_needed(rate) / CORNERS)
            played = play_arms(
                pool, tmp, formation, defence, games,
                {"default": {"transcript": True, "rules": {}},
                 "live": {"transcript": True, "rules": args.live}},
            )  # fmt: skip
            print(f"{name}: {games} games of {CORNERS} corners per rule")

            # 2. the default games' corners, judged again under every variant
            lines = [transcript(Path(f"{tmp}/{defence}-default-{seed}")) for seed in range(games)]
            judgements = {
                label: [c for game in lines for c in judged(game, rules)]
                for label, rules in VARIANTS.items()
            }
            base = judgements["default (grace 10)"]
            live = [c[0] for game in played["default"] for c in game.provenance["corners"]]
            if live != [o for o, _ in base]:
                raise SystemExit(f"{name}: the replay of the default rules differs from the game")
            cycles = float(np.mean([c for _, c in base]))
            print(f"  the {len(base)} corners of the default games, judged under each rule:")
            for label, corners in judgements.items():
                flips = Counter(
                    (a[0], b[0])
                    for a, b in zip(base, corners, strict=True)
                    if a != b and a[0] != b[0]
                )
                spent = float(np.mean([c for _, c in corners]))
                changes = ", ".join(f"{n} {a} -> {b}" for (a, b), n in sorted(flips.items()))
                print(f"    {label:<20} {sum(flips.values()):>3} outcomes changed"
                      f"{f' ({changes})' if changes else ''}; staging to verdict {spent:.1f} "
                      f"cycles ({cycles / spent:.2f}x fewer)")  # fmt: skip

            # 3. live, side by side
            labels = ("default", live_name)
            outcome_test("rules", labels, (played["default"], played["live"]))
            summaries = (summary(played["default"]), summary(played["live"]))
            print(f"  success rate: {summaries[0]['success']:.3f} vs {summaries[1]['success']:.3f}")
            cost(labels, summaries)
    print(f"wall time {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
