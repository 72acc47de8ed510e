"""One decision engine: the planner and the simulator decide alike on the same sample paths.

`cornerfarm validate` and the decision benchmark simulate campaigns with
`simulate.simulate`; the coordinator decides a real campaign with `planner.plan_cluster`.
Both go through `judge.decide`. Driven along the very same corner-kick outcomes, they must
take the same decisions, retire the same formations and reach the same association.
"""

from __future__ import annotations

import numpy as np
import pytest

from cornerfarm.common.stats import judge
from cornerfarm.common.stats.compare import EQUAL, GREATER, Verdict
from cornerfarm.common.stats.planner import ArmCounts, PairVerdict, plan_cluster
from cornerfarm.common.stats.policy import DecisionPolicy
from cornerfarm.common.stats.simulate import simulate

CORNERS = 37
NAMES = ("F1", "F2", "F3")


def _paths(rng: np.random.Generator, rates: np.ndarray, kicks: int) -> np.ndarray:
    return (rng.random((*rates.shape, kicks)) < rates[:, :, None]).astype(np.int8)


def _plan_along(
    path: np.ndarray, policy: DecisionPolicy, capacity: int = 0
) -> tuple[list[PairVerdict], str, int]:
    """Run the planner on one cluster whose corner kicks come from `path` (K, T)."""
    cum = [np.concatenate([[0], np.cumsum(row)]) for row in path]
    games = dict.fromkeys(NAMES, 0)
    decided: list[PairVerdict] = []
    rounds = 0
    rng = np.random.default_rng(0)
    while True:
        arms = {
            f: ArmCounts(
                games[f],
                games[f] * CORNERS,
                int(cum[i][games[f] * CORNERS]),
                tuple(
                    (CORNERS, int(cum[i][(g + 1) * CORNERS] - cum[i][g * CORNERS]))
                    for g in range(games[f])
                ),
            )
            for i, f in enumerate(NAMES)
        }
        plan = plan_cluster("c", arms, {}, decided, policy, rng, capacity=capacity)
        decided = list(plan.decided)
        if plan.finished:
            assert plan.association is not None
            return decided, plan.association.formation, rounds
        for formation in plan.schedule:
            games[formation] += 1
        rounds += 1


@pytest.mark.parametrize(
    "policy",
    [
        DecisionPolicy(block_games=2),
        DecisionPolicy(block_games=1, goal="ranking"),
        DecisionPolicy(block_games=1, rule="glr"),
        DecisionPolicy(block_games=3, rule="glr", goal="ranking"),
        DecisionPolicy(block_games=1, check_order="sign-first", rope=(-0.04, 0.04)),
        DecisionPolicy(block_games=1, rule="odds"),
        DecisionPolicy(block_games=2, rule="odds", goal="ranking"),
        DecisionPolicy(rule="odds", allocation="balanced"),
    ],
    ids=[
        "paper-best",
        "paper-ranking",
        "glr-best",
        "glr-ranking",
        "paper-wide-rope",
        "odds-best",
        "odds-ranking",
        "odds-balanced",
    ],
)
def test_planner_and_simulator_decide_alike_on_the_same_paths(policy: DecisionPolicy) -> None:
    rng = np.random.default_rng(7)
    runs = 12
    rates = rng.uniform(0.15, 0.45, size=(runs, len(NAMES)))
    if policy.rule == "paper":
        rates[:3, 1] = rates[:3, 0]  # clusters with two equal formations: only ROPEs end them
    else:
        gaps = np.array([rng.permutation([0.0, 0.07, 0.14]) for _ in range(runs)])
        rates = rates[:, :1] + gaps  # GLR has no "equal": every pair must be apart
    paths = _paths(rng, rates, 60_000)
    if policy.rule == "odds":  # the odds rule pairs games: simulate them as games
        capacity = 2 if policy.allocation == "balanced" else 0
        per_step, unit = (capacity or policy.block_games), CORNERS
    else:
        capacity, per_step, unit = 0, policy.block_games * CORNERS, 1
    sim = simulate(rates, policy, rng, per_step, max_steps=10_000, paths=paths, unit=unit)
    retired = sim.board.retired()
    for r in range(runs):
        decided, formation, rounds = _plan_along(paths[r], policy, capacity)
        assert sim.steps[r] == rounds, f"run {r}: rounds"
        planned = {(d.better, d.worse, d.verdict) for d in decided}
        simulated = {
            (NAMES[i], NAMES[j], Verdict.EQUAL if sim.board.equal[r, i, j] else Verdict.GREATER)
            for i in range(len(NAMES))
            for j in range(len(NAMES))
            if sim.board.better[r, i, j]
        }
        assert planned == simulated, f"run {r}: decisions"
        assert {d.worse for d in decided} == {NAMES[i] for i in np.flatnonzero(retired[r])}
        assert formation == NAMES[sim.chosen[r]], f"run {r}: association"


def test_decide_keeps_a_step_consistent_and_reports_what_it_took() -> None:
    """Within one step, a pair that earlier verdicts settle is not compared (goal best)."""
    policy = DecisionPolicy()
    n = np.array([[4000, 4000, 4000]])
    k = np.array([[2000, 800, 400]])  # F1 far ahead of both; F2 ahead of F3
    board = judge.Board.empty(1, 3)
    taken = judge.decide(board, n, k, policy)
    assert taken == [(0, 0, 1, GREATER), (0, 0, 2, GREATER)]  # F2-F3: F2 already retired
    assert board.finished(policy.goal)[0]
    ranking = judge.ranking(board, n, k, policy)[0]
    assert [NAMES[i] for i in ranking] == ["F1", "F2", "F3"]
    # goal ranking: F2 against F3 is still open after the same two verdicts
    ranked = DecisionPolicy(goal="ranking")
    board = judge.Board.empty(1, 3)
    taken = judge.decide(board, n, k, ranked)
    assert taken[-1] == (0, 1, 2, GREATER)
    assert not board.active(ranked.goal).any()


def test_equal_verdicts_break_ties_by_variance() -> None:
    policy = DecisionPolicy(rope=(-0.05, 0.05))
    n = np.array([[20000, 18000]])
    k = np.array([[4000, 3600]])  # same mean; F1 has more kicks, so less variance
    board = judge.Board.empty(1, 2)
    assert judge.decide(board, n, k, policy) == [(0, 0, 1, EQUAL)]
    assert board.equal[0, 0, 1] and board.better[0, 0, 1]


def _opponent_paths(rng: np.random.Generator, rates: np.ndarray, games: int) -> np.ndarray:
    """(R, K, games * CORNERS) kick outcomes whose g-th game is against opponent g mod S
    of `rates` (R, K, S), as the coordinator plays a cluster of several opponents."""
    turn = np.arange(games) % rates.shape[2]
    per_game = rates[:, :, turn]  # (R, K, games)
    kicks = np.repeat(per_game, CORNERS, axis=2)
    return (rng.random(kicks.shape) < kicks).astype(np.int8)


def _plan_with_opponents(
    path: np.ndarray, policy: DecisionPolicy, opponents: int, capacity: int
) -> tuple[list[PairVerdict], str, int]:
    """The planner on one cluster of `opponents` teams whose games come from `path`."""
    from cornerfarm.common.stats.planner import round_counts

    games = dict.fromkeys(NAMES, 0)
    decided: list[PairVerdict] = []
    steps = 0
    rng = np.random.default_rng(0)
    while True:
        arms = {}
        for i, f in enumerate(NAMES):
            series = tuple(
                (CORNERS, int(path[i, g * CORNERS : (g + 1) * CORNERS].sum()))
                for g in range(games[f])
            )
            n, k = sum(s[0] for s in series), sum(s[1] for s in series)
            arms[f] = ArmCounts(games[f], n, k, series, round_counts(series, opponents))
        plan = plan_cluster("c", arms, {}, decided, policy, rng, capacity=capacity)
        decided = list(plan.decided)
        if plan.finished:
            assert plan.association is not None
            return decided, plan.association.formation, steps
        for formation in plan.schedule:
            games[formation] += 1
        steps += 1


@pytest.mark.parametrize(
    "policy",
    [
        DecisionPolicy(block_games=1, rule="glr"),
        DecisionPolicy(block_games=3, rule="glr", goal="ranking"),
        DecisionPolicy(block_games=2),
        DecisionPolicy(rule="odds", allocation="balanced"),
        DecisionPolicy(rule="odds", allocation="balanced", unit="game"),
        DecisionPolicy(block_games=2, rule="odds", unit="game", goal="ranking"),
    ],
    ids=["glr", "glr-ranking", "paper", "odds-kick", "odds-game", "odds-game-ranking"],
)
def test_with_several_opponents_the_planner_and_simulator_decide_alike(
    policy: DecisionPolicy,
) -> None:
    """Clusters of two opponents whose rates differ: each formation's games take turns
    between them; both decide on the same games (GLR on complete rounds)."""
    rng = np.random.default_rng(11)
    runs, opponents = 10, 2
    base = rng.uniform(0.15, 0.45, size=(runs, 1, opponents))
    gaps = np.array([rng.permutation([0.0, 0.08, 0.16]) for _ in range(runs)])[:, :, None]
    rates = np.clip(base + gaps + rng.uniform(-0.1, 0.1, size=(runs, 1, opponents)), 0.02, 0.95)
    if policy.rule == "paper":
        rates[:3, 1] = rates[:3, 0]
    paths = _opponent_paths(rng, rates, 1500)
    capacity = 2 if policy.allocation == "balanced" else 0
    per_step = capacity or policy.block_games
    sim = simulate(rates, policy, rng, per_step, 10_000, paths=paths, unit=CORNERS)
    for r in range(runs):
        decided, formation, steps = _plan_with_opponents(paths[r], policy, opponents, capacity)
        assert sim.steps[r] == steps, f"run {r}: steps"
        planned = {(d.better, d.worse, d.verdict) for d in decided}
        simulated = {
            (NAMES[i], NAMES[j], Verdict.EQUAL if sim.board.equal[r, i, j] else Verdict.GREATER)
            for i in range(len(NAMES))
            for j in range(len(NAMES))
            if sim.board.better[r, i, j]
        }
        assert planned == simulated, f"run {r}: decisions"
        assert formation == NAMES[sim.chosen[r]], f"run {r}: association"
