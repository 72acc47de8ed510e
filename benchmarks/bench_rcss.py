"""Corner kicks per minute on this machine for 1, 2, ... real games at once.

For each level c it plays c games at the same time, then the same c games one at a
time, and prints both wall times and their ratio (how much faster running them together
is). Then, over every game played, where a corner's cycles go (from the games'
provenance): staging to the kick, the kick to the verdict, and what a game spends
between its corners (restaging included), with corners per CPU-minute. Needs
rcssserver and helios-base, found as the tests find them:

    CORNERFARM_RCSSSERVER=... CORNERFARM_HELIOS_DIR=... python benchmarks/bench_rcss.py \
        --levels 1,2,3 --corners 37

With --situations, the same split for each set play of the shipped
examples/setplays.yaml (its formations and defences, the first of each against each
defence in turn), --games games of each, --levels' first value at once:

    python benchmarks/bench_rcss.py --situations corner_kick,free_kick,kick_in --games 6
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cornerfarm.common.campaign.jobs import job_for
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.worker.backends.base import GameOutcome
from cornerfarm.worker.rcss.backend import RcssBackend
from cornerfarm.worker.rcss.cpu import game_cpu_s
from cornerfarm.worker.rcss.slots import auto_slots
from tests import rcsskit


def play(corners: int, seed: int, workdir: str) -> GameOutcome:
    params, why = rcsskit.find_rcss()
    assert params is not None, why
    job = msgspec.structs.replace(rcsskit.job(params, corners), seed=seed, job_id=f"bench-{seed}")
    return RcssBackend().play(job, Path(workdir))


def play_set_plays(situation: str, corners: int, seed: int, workdir: str) -> GameOutcome:
    """One game of `situation` from the shipped set-play campaign."""
    campaign = load_campaign(example_path("setplays.yaml"))
    keys = [k for k in campaign.clusters if campaign.situation_of(k).situation == situation]
    key = keys[seed % len(keys)]
    formation = campaign.formations_of(key)[0].name
    opponent = campaign.opponents_of(key)[0].name
    job = job_for(campaign, f"bench-{situation}-{seed}", 1, key, formation, opponent, seed)
    job = msgspec.structs.replace(job, corner_kicks=corners)
    return RcssBackend().play(job, Path(workdir))


def run_set_plays(situations: list[str], games: int, at_once: int, corners: int) -> None:
    """Each set play's games, and where their cycles go."""
    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix="bench-rcss-") as tmp:
        for situation in situations:
            started = time.monotonic()
            with ProcessPoolExecutor(max_workers=at_once, mp_context=context) as pool:
                futures = [
                    pool.submit(
                        play_set_plays,
                        situation,
                        corners,
                        seed,
                        str(Path(tmp) / f"{situation}-{seed}"),
                    )
                    for seed in range(games)
                ]
                outcomes = [f.result() for f in futures]
            wall = time.monotonic() - started
            played = sum(o.n for o in outcomes)
            counts: dict[str, int] = {}
            for o in outcomes:
                for name, n in o.outcomes.items():
                    counts[name] = counts.get(name, 0) + n
            print(f"\n{situation}: {games} games of {corners}, {at_once} at once, {wall:.1f} s "
                  f"wall ({played / wall * 60:.0f} set plays a minute); outcomes "
                  + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()) if v))  # fmt: skip
            print_split(outcomes, "set play")


def run(games: int, at_once: int, corners: int, root: Path, tag: str) -> tuple[float, list]:
    """Wall time of `games` games with `at_once` running concurrently, and their outcomes."""
    context = multiprocessing.get_context("spawn")
    started = time.monotonic()
    with ProcessPoolExecutor(max_workers=at_once, mp_context=context) as pool:
        futures = [
            pool.submit(play, corners, seed, str(root / f"{tag}-{seed}")) for seed in range(games)
        ]
        outcomes = [f.result() for f in futures]
    return time.monotonic() - started, outcomes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", default="1,2,3", help="concurrent games to try")
    parser.add_argument("--corners", type=int, default=37, help="corner kicks per game")
    parser.add_argument(
        "--situations", default=None, help="set plays of examples/setplays.yaml, comma-separated"
    )
    parser.add_argument("--games", type=int, default=6, help="with --situations: games of each")
    args = parser.parse_args()
    params, why = rcsskit.find_rcss()
    if params is None:
        print(f"skipped: {why}")
        return 0
    levels = [int(v) for v in args.levels.split(",")]
    if args.situations:
        print(f"cores: {os.cpu_count()}, set plays per game: {args.corners}")
        run_set_plays(args.situations.split(","), args.games, levels[0], args.corners)
        return 0
    print(
        f"cores: {os.cpu_count()}, auto_slots(): {auto_slots()}, corners per game: {args.corners}"
    )
    print(
        f"{'at once':>7} {'games':>5} {'wall s':>7} {'corners/min':>11} "
        f"{'one at a time s':>15} {'ratio':>6} {'cpu s/game':>10} {'restaged':>8}"
    )
    played: list[GameOutcome] = []
    with tempfile.TemporaryDirectory(prefix="bench-rcss-") as tmp:
        root = Path(tmp)
        for c in levels:
            together, outcomes = run(c, c, args.corners, root, f"together{c}")
            alone, alone_outcomes = run(c, 1, args.corners, root, f"alone{c}")
            played += outcomes + alone_outcomes
            corners = sum(o.n for o in outcomes)
            cpu = sum(game_cpu_s(o.provenance) for o in outcomes) / c
            restaged = sum(o.provenance["restaged"] for o in outcomes)
            print(
                f"{c:>7} {c:>5} {together:>7.1f} {corners / together * 60:>11.0f} "
                f"{alone:>15.1f} {alone / together:>6.2f} {cpu:>10.1f} {restaged:>8}",
                flush=True,
            )
    print_split(played)
    return 0


def print_split(games: list[GameOutcome], what: str = "corner") -> None:
    """Mean cycles per corner (or other set play) by phase, per CPU-minute and who spent
    the CPU, over `games`."""
    corners = [c for g in games for c in g.provenance["corners"]]
    kick = sum(c[1] for c in corners) / len(corners)
    verdict = sum(c[2] - c[1] for c in corners) / len(corners)
    total = sum(g.provenance["cycles"] for g in games) / len(corners)
    cpu = sum(game_cpu_s(g.provenance) for g in games)
    roles = {role: sum(g.provenance["cpu_split_s"][role] for g in games)
             for role in games[0].provenance["cpu_split_s"]}  # fmt: skip
    restaged = sum(g.provenance["restaged"] for g in games)
    print(
        f"\ncycles per {what} over {len(games)} games ({len(corners)} {what}s, {restaged} "
        f"restaged): {total:.1f} in all = staging to kick {kick:.1f} + kick to verdict "
        f"{verdict:.1f} + between {what}s {total - kick - verdict:.1f}; "
        f"{len(corners) / cpu * 60:.1f} {what}s per CPU-minute ({cpu / len(games):.1f} CPU s "
        "per game)"
    )
    played = sum(roles.values())
    print(
        "CPU by role until the last verdict: "
        + ", ".join(f"{role} {seconds / played:.0%}" for role, seconds in roles.items())
        + f" ({played / len(games):.1f} CPU s per game)"
    )


if __name__ == "__main__":
    sys.exit(main())
