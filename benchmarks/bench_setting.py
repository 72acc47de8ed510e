"""Does a setting of the rcss backend change the corners? Outcomes and cost, side by side.

For each pairing it plays the same seeds with the backend's defaults and with the
setting (`--variant`, backend params as YAML; by default `{taker_at_ball: true}`, the
corner taker staged at the ball instead of walking there), two games at a time,
alternating, and prints per arm:
- the outcome counts (goal, shot on target, captured, out, foul, offside, timeout) and
  a chi-square test of equal outcome distributions;
- the success rate (goal or shot on target) and a two-proportion z-test;
- cycles per corner by phase, corners per CPU-minute (every process of the game and its
  trainer) and per minute of a game slot (wall time: what a farm's slot delivers).

Games per arm are chosen before the run, per pairing, for 80% power to detect a
5-point change of the success rate at the 5% level (two-sided, normal approximation),
from the pairing's success rate measured in earlier real campaigns; `--games N` plays N
instead (for a cost alone: the tests then have less power). Needs rcssserver and
helios-base, found as the tests find them:

    CORNERFARM_RCSSSERVER=... CORNERFARM_HELIOS_DIR=... python benchmarks/bench_setting.py \
        [--variant '{server_options: {"server::synch_micro_sleep": 1000}}'] [--games 4]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import msgspec
import numpy as np
import yaml
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cornerfarm.common.errors import GameFailedError
from cornerfarm.worker.backends.base import GameOutcome
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.cpu import game_cpu_s
from cornerfarm.worker.rcss.outcomes import OUTCOMES
from tests import rcsskit

CORNERS = 37
PAIRINGS = {"F1 vs ManA": ("F1", "ManA", 0.235), "F1 vs ZoneA": ("F1", "ZoneA", 0.048)}
"""Pairing -> (formation, defence, its success rate in earlier real campaigns)."""
EFFECT = 0.05
SUCCESS = ("goal", "shot_on_target")
RETRIES = 3


def corners_needed(
    p: float, effect: float = EFFECT, alpha: float = 0.05, power: float = 0.8
) -> int:
    """Corner kicks per staging for `power` to detect p -> p + effect (two-sided)."""
    z = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    q = p + effect
    return math.ceil(z * z * (p * (1 - p) + q * (1 - q)) / effect**2)


def play(formation: str, defence: str, seed: int, workdir: str, **params: object) -> GameOutcome:
    """One real game of the pairing; `params` are further rcss backend settings."""
    found, why = rcsskit.find_rcss()
    assert found is not None, why
    root = rcsskit.formation_dirs()[0].parent.parent
    job = rcsskit.job(
        {**found, **params},
        CORNERS,
        formation=formation,
        opponent=defence,
        formation_spec={"name": formation, "team": "Attack",
                        "formation_dir": str(root / "formations" / formation)},
        opponent_spec={"name": defence, "formation_dir": str(root / "opponents" / defence)},
    )  # fmt: skip
    job = msgspec.structs.replace(job, seed=seed, job_id=f"game-{Path(workdir).name}")
    for attempt in range(1, RETRIES + 1):  # as a farm would: a failed game is played again
        try:
            return RcssBackend().play(job, Path(workdir) / str(attempt))
        except GameFailedError:
            if attempt == RETRIES:
                raise
    raise AssertionError("unreachable")


def play_arms(
    pool: ProcessPoolExecutor,
    root: str,
    formation: str,
    defence: str,
    games: int,
    arms: dict[str, dict[str, object]],
) -> dict[str, list[GameOutcome]]:
    """`games` games of the pairing per arm (arm -> backend params), submitted alternately
    so that every arm sees the same machine; game `seed` of arm A plays in
    ROOT/DEFENCE-A-SEED."""
    futures: dict[str, list] = {arm: [] for arm in arms}
    for seed in range(games):
        for arm, params in arms.items():
            workdir = f"{root}/{defence}-{arm}-{seed}"
            futures[arm].append(pool.submit(play, formation, defence, seed, workdir, **params))
    return {arm: [f.result() for f in fs] for arm, fs in futures.items()}


def summary(games: list[GameOutcome]) -> dict[str, float]:
    corners = [c for g in games for c in g.provenance["corners"]]
    cpu = sum(game_cpu_s(g.provenance) for g in games)
    return {
        "corners": len(corners),
        "kick": float(np.mean([c[1] for c in corners])),
        "verdict": float(np.mean([c[2] - c[1] for c in corners])),
        "cycles": sum(g.provenance["cycles"] for g in games) / len(corners),
        "per_cpu_minute": len(corners) / cpu * 60,
        "per_slot_minute": len(corners) / sum(g.provenance["wall_s"] for g in games) * 60,
        "success": sum(g.outcomes[s] for g in games for s in SUCCESS) / len(corners),
    }


def outcome_test(
    kind: str, labels: tuple[str, str], groups: tuple[list[GameOutcome], list[GameOutcome]]
) -> None:
    """The two groups' outcome counts, and a chi-square test of equal distributions."""
    table = np.array([[sum(g.outcomes[o] for g in games) for o in OUTCOMES] for games in groups])
    used = table.sum(axis=0) > 0
    chi2, p, dof, _ = stats.chi2_contingency(table[:, used])
    width = max(16, *(len(label) + 1 for label in labels))
    print(f"  {kind:<{width}}" + "".join(f"{o:>15}" for o in OUTCOMES))
    for label, row in zip(labels, table, strict=True):
        print(f"  {label:<{width}}" + "".join(f"{v:>15d}" for v in row))
    print(f"  outcome distributions: chi2 {chi2:.2f}, {dof} dof, p = {p:.3f}")


def cost(labels: tuple[str, str], summaries: tuple[dict[str, float], dict[str, float]]) -> None:
    """Cycles per corner by phase and corners per CPU-minute, side by side, and the ratio."""
    width = max(16, *(len(label) + 1 for label in labels))
    for label, s in zip(labels, summaries, strict=True):
        print(
            f"  {label:<{width}} cycles per corner {s['cycles']:.1f} (to kick "
            f"{s['kick']:.1f}, to verdict {s['verdict']:.1f}); "
            f"{s['per_cpu_minute']:.1f} corners per CPU-minute, "
            f"{s['per_slot_minute']:.1f} per minute of a game slot"
        )
    gain = summaries[1]["per_cpu_minute"] / summaries[0]["per_cpu_minute"]
    wall = summaries[1]["per_slot_minute"] / summaries[0]["per_slot_minute"]
    print(f"  corners per CPU-minute: {gain:.2f}x; per slot-minute: {wall:.2f}x", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at-once", type=int, default=2)
    parser.add_argument(
        "--variant", default="{taker_at_ball: true}", help="backend params to compare (YAML)"
    )
    parser.add_argument("--games", type=int, default=0, help="games per arm (0: for power)")
    args = parser.parse_args()
    variant = yaml.safe_load(args.variant)
    if not isinstance(variant, dict) or not variant:
        parser.error(f"--variant must be a YAML mapping of backend params, got {args.variant!r}")
    if rcsskit.find_rcss()[0] is None:
        print(f"skipped: {rcsskit.find_rcss()[1]}")
        return 0
    labels = ("default", yaml.safe_dump(variant, default_flow_style=True, width=60).strip())
    started = time.monotonic()
    with (
        tempfile.TemporaryDirectory(prefix="bench-setting-") as tmp,
        ProcessPoolExecutor(args.at_once) as pool,
    ):
        for name, (formation, defence, rate) in PAIRINGS.items():
            games = args.games or math.ceil(corners_needed(rate) / CORNERS)
            arms = play_arms(
                pool, tmp, formation, defence, games, {"default": {}, "variant": variant}
            )
            played = [arms["default"], arms["variant"]]
            base, other = summary(played[0]), summary(played[1])
            k = [round(s["success"] * s["corners"]) for s in (base, other)]
            n = [base["corners"], other["corners"]]
            pooled = sum(k) / sum(n)
            z = (k[1] / n[1] - k[0] / n[0]) / math.sqrt(
                pooled * (1 - pooled) * (1 / n[0] + 1 / n[1])
            )
            p_success = 2 * stats.norm.sf(abs(z))
            print(f"{name}: {games} games of {CORNERS} corners per arm "
                  f"({corners_needed(rate)} corners needed for 80% power at +{EFFECT:.2f} "
                  f"from {rate:.3f})")  # fmt: skip
            outcome_test("setting", labels, (played[0], played[1]))
            print(f"  success rate: {base['success']:.3f} vs {other['success']:.3f}, "
                  f"z = {z:.2f}, p = {p_success:.3f}")  # fmt: skip
            cost(labels, (base, other))
    print(f"wall time {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
