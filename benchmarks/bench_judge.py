"""The set-play judge read against the game logs: every verdict of real games, per set play.

Plays --games games of each set play of the shipped examples/setplays.yaml (rcssserver
and helios-base, the campaign's own formations and defences) with the server's game log
on. Then it reads each log on its own, with rules written here from the play modes and
the show frames (not the trainer's code): a set play starts at the trainer's
`(playmode T MODE_l)`, is kicked at `play_on`, and ends as

- goal: `goal_l`; foul, offside: the mode that stops play (`foul_*`, `back_pass_*`, ...;
  `offside_l`); out: `goal_kick_r`, `kick_in_*`, `corner_kick_*` with no touch before
  (the set play's own mode after the kick is the referee's, or the trainer staging the
  next one: 150 frames or more after the kick, a time-out's);
- captured: a keeper's catch (`goalie_catch_ball_r`, or in the log only `free_kick_r`),
  `goal_r`, or a defender within 1.5 x (kickable margin + player size + ball size) of
  the ball for 2 frames (or kicking or tackling within 3 m more of it), and no goal,
  foul or offside before the 10 frames after it (the judge's grace) ran out; an out or a
  time-out after such a touch too;
- box_possession (kick-ins): an attacker within kickable distance (the touch radius /
  1.5) of the ball for 2 frames, the ball in the penalty area, before any such touch;
- the rest (no end, no touch): timeout or shot_on_target, which needs the ball's
  velocity: not told apart here, counted as one.

Each set play's verdict from the live trainer (the game's provenance) is compared with
the log's account; disagreements are printed with both. Needs rcssserver and
helios-base, found as the tests find them:

    CORNERFARM_RCSSSERVER=... CORNERFARM_HELIOS_DIR=... python benchmarks/bench_judge.py \\
        --games 3 --set-plays 20
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cornerfarm.common.campaign.jobs import job_for
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.opponents.rcglog import PlayModeChange, ShowFrame, read_log
from cornerfarm.worker.rcss.backend import RcssBackend
from tests import rcsskit

TOUCH = 1.5 * (0.7 + 0.3 + 0.085)
HOLD = TOUCH / 1.5
GRACE = 10
PLAY_TIMEOUT = 150
KICK, TACKLE = 0x2, 0x1000
"""Player state bits of the log (rcssserver's show: kicked, tackled)."""
STOPS_OUT = ("goal_kick", "kick_in", "corner_kick")
STOPS_FOUL = ("foul_", "back_pass", "free_kick_fault", "catch_fault", "illegal_defense")
STOPS_FOUL += ("indirect_free_kick_r", "penalty_kick")
NOT_TOLD_APART = "timeout|shot_on_target"


@dataclass
class Segment:
    """One staged set play in the log: its modes and frames after the kick."""

    kicked: bool = False
    modes: list[tuple[int, str]] | None = None
    frames: list[tuple[tuple[float, float], list[tuple[str, float, float, int]]]] | None = None


def segments(path: Path, stem: str) -> list[Segment]:
    """The log's staged set plays, in order (the trainer's restaged ones included)."""
    out: list[Segment] = []
    current: Segment | None = None
    for event in read_log(path):
        if isinstance(event, PlayModeChange):
            if event.mode == f"{stem}_l":
                if current is not None and current.kicked:  # the referee's, or the next
                    current.modes.append((len(current.frames), event.mode))  # staging
                current = Segment(modes=[], frames=[])
                out.append(current)
            elif current is not None:
                if event.mode == "play_on" and not current.kicked:
                    current.kicked = True
                elif current.kicked:
                    current.modes.append((len(current.frames), event.mode))
        elif isinstance(event, ShowFrame) and current is not None and current.kicked:
            snap = event.snapshot()
            players = [
                ("att" if p.side == "l" else "def", p.x, p.y, p.state)
                for p in snap.players
                if p.on_field
            ]
            current.frames.append((snap.ball, players))
    return out


def account(segment: Segment, box_control: bool, stem: str) -> str:
    """What the log says became of one kicked set play (see the module docstring)."""
    assert segment.modes is not None and segment.frames is not None
    end_frame, end = next(
        ((i, m) for i, m in segment.modes if _stops(m)), (len(segment.frames), None)
    )
    near = held = 0
    touch = None
    for i, (ball, players) in enumerate(segment.frames[:end_frame]):
        bx, by = ball
        defenders = [(math.hypot(x - bx, y - by), st) for s, x, y, st in players if s == "def"]
        d_def = min((d for d, _ in defenders), default=99)
        d_att = min((math.hypot(x - bx, y - by) for s, x, y, _ in players if s == "att"),
                    default=99)  # fmt: skip
        near = near + 1 if d_def <= TOUCH else 0
        kicked = any(st & (KICK | TACKLE) and d <= TOUCH + 3.0 for d, st in defenders)
        if touch is None and (near >= 2 or kicked):
            touch = i
        in_box = bx >= 36.0 and abs(by) <= 20.16
        held = held + 1 if (in_box and d_att <= HOLD and touch is None) else 0
        if box_control and touch is None and held >= 2:
            return "box_possession"
    if touch is not None and end_frame - touch > GRACE:  # the grace ran out first
        return "captured"
    if end == "goal_l":
        return "goal"
    if end is not None and end == "offside_l":
        return "offside"
    if end is not None and end.startswith(STOPS_FOUL):  # a foul is a foul, touched or not
        return "foul"
    if touch is not None:
        return "captured"
    if end == f"{stem}_l" and end_frame >= PLAY_TIMEOUT:  # restaged after a time-out
        return NOT_TOLD_APART
    if end is None:
        return NOT_TOLD_APART
    if end in ("goalie_catch_ball_r", "goal_r", "free_kick_r"):  # a catch: only free_kick_r
        return "captured"
    if end.startswith(STOPS_OUT):
        return "out"
    return NOT_TOLD_APART


def _stops(mode: str) -> bool:
    return mode != "play_on"


def play(situation: str, set_plays: int, seed: int, workdir: str) -> tuple[list, str]:
    campaign = load_campaign(example_path("setplays.yaml"))
    keys = [k for k in campaign.clusters if campaign.situation_of(k).situation == situation]
    key = keys[seed % len(keys)]
    formations = campaign.formations_of(key)
    formation = formations[seed % len(formations)].name
    opponent = campaign.opponents_of(key)[0].name
    job = job_for(campaign, f"judge-{situation}-{seed}", 1, key, formation, opponent, seed)
    params = {**job.params, "game_log": True}
    job = msgspec.structs.replace(job, corner_kicks=set_plays, params=params)
    outcome = RcssBackend().play(job, Path(workdir))
    return outcome.provenance["corners"], f"{formation} vs {opponent}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=3, help="games of each set play")
    parser.add_argument("--set-plays", type=int, default=20, help="set plays per game")
    parser.add_argument("--situations", default="corner_kick,free_kick,kick_in")
    parser.add_argument("--at-once", type=int, default=2)
    args = parser.parse_args()
    params, why = rcsskit.find_rcss()
    if params is None:
        print(f"skipped: {why}")
        return 0
    campaign = load_campaign(example_path("setplays.yaml"))
    started = time.monotonic()
    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix="bench-judge-") as tmp:
        for situation in args.situations.split(","):
            plan = next(s for s in campaign.situations if s.situation == situation)
            box = "box_possession" in plan.success
            with ProcessPoolExecutor(max_workers=args.at_once, mp_context=context) as pool:
                futures = {
                    seed: pool.submit(
                        play,
                        situation,
                        args.set_plays,
                        seed,
                        str(Path(tmp) / f"{situation}-{seed}"),
                    )
                    for seed in range(args.games)
                }
                played = {seed: f.result() for seed, f in futures.items()}
            agree = total = 0
            untold = 0
            wrong: list[str] = []
            for seed, (verdicts, pairing) in played.items():
                log = Path(tmp) / f"{situation}-{seed}" / "game.rcg.gz"
                kicked = [s for s in segments(log, situation) if s.kicked]
                for i, (live, *_rest) in enumerate(verdicts):
                    total += 1
                    said = (
                        account(kicked[i], box, situation)
                        if i < len(kicked)
                        else "missing in the log"
                    )
                    if said == NOT_TOLD_APART and live in ("timeout", "shot_on_target"):
                        agree += 1
                        untold += 1
                    elif said == live or (live == "shot_on_target" and said in ("out", "captured")):
                        agree += 1
                    else:
                        wrong.append(f"  {pairing} seed {seed} set play {i + 1}: live {live}, "
                                     f"log {said}")  # fmt: skip
            print(f"{situation}: {total} set plays in {args.games} games; the log agrees with "
                  f"{agree} ({agree / max(total, 1):.1%}; {untold} timeout or shot not told "
                  f"apart; a shot that ends out or caught counts as agreeing)")  # fmt: skip
            for line in wrong:
                print(line)
    print(f"wall time {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
