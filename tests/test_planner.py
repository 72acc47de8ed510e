"""The planner the coordinator drives: scheduling, sticky decisions, budget, finishing."""

from __future__ import annotations

import numpy as np
import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.stats.planner import ArmCounts, PairVerdict, plan_cluster
from cornerfarm.common.stats.policy import DecisionPolicy

ZERO = ArmCounts(0, 0, 0)


def plan(arms, policy=None, in_flight=None, decided=(), seed=0, capacity=8):
    return plan_cluster(
        "c1",
        arms,
        in_flight or {},
        decided,
        policy or DecisionPolicy(),
        np.random.default_rng(seed),
        capacity,
    )


def counts(games: int, rate: float, kicks: int = 37) -> ArmCounts:
    return ArmCounts(games, games * kicks, round(games * kicks * rate))


def test_single_formation_finishes_at_once() -> None:
    result = plan({"only": ZERO})
    assert result.finished and result.schedule == ()
    assert result.association.formation == "only"
    assert result.association.reason == "decided"
    assert result.association.ratio is None
    assert result.formations[0].status == "best"


def test_blocks_schedule_a_round_for_every_active_formation() -> None:
    result = plan({"B": ZERO, "A": ZERO, "C": ZERO}, DecisionPolicy(block_games=2))
    assert result.schedule == ("A", "B", "C", "A", "B", "C")
    assert not result.finished and result.decided == ()
    assert [f.status for f in result.formations] == ["active"] * 3


def test_blocks_wait_for_games_in_flight_without_deciding() -> None:
    arms = {"A": counts(60, 0.30), "B": counts(60, 0.15)}
    waiting = plan(arms, in_flight={"B": 1})
    assert waiting.schedule == () and waiting.decided == () and not waiting.finished
    done = plan(arms)
    assert done.finished and done.association.formation == "A"
    assert done.decided[0].better == "A" and done.decided[0].verdict == "greater"
    assert done.decided[0].detail.startswith("HDI of difference [")


def test_best_goal_retires_the_decidedly_worse_and_goes_on_with_the_rest() -> None:
    arms = {"A": counts(30, 0.30), "B": counts(30, 0.29), "C": counts(30, 0.10)}
    result = plan(arms, DecisionPolicy(block_games=3))
    status = {f.formation: f.status for f in result.formations}
    assert status == {"A": "active", "B": "active", "C": "retired"}
    assert sorted(result.schedule) == ["A"] * 3 + ["B"] * 3
    assert not result.finished


def test_decisions_are_sticky() -> None:
    # The posteriors now favour B, but A > B was decided before: it stays.
    old = (PairVerdict("A", "B", "greater", "HDI of difference [0.001, 0.050]"),)
    result = plan({"A": counts(10, 0.2), "B": counts(10, 0.4)}, decided=old)
    assert result.decided == old
    assert result.finished and result.association.formation == "A"
    assert result.association.ranking == ("A", "B")


def test_same_inputs_give_the_same_plan() -> None:
    arms = {"A": counts(5, 0.25), "B": counts(7, 0.2), "C": counts(6, 0.22)}
    policy = DecisionPolicy(rule="glr", allocation="top-two")
    assert plan(arms, policy, seed=4) == plan(arms, policy, seed=4)


def test_top_two_schedules_up_to_capacity_and_decides_with_games_in_flight() -> None:
    policy = DecisionPolicy(rule="glr", allocation="top-two")
    arms = {"A": counts(20, 0.25), "B": counts(20, 0.22), "C": ZERO}
    result = plan(arms, policy, in_flight={"A": 3}, capacity=5)
    assert len(result.schedule) == 5 and set(result.schedule) <= {"A", "B", "C"}
    clear = {"A": counts(100, 0.40), "B": counts(100, 0.10)}
    decided = plan(clear, policy, in_flight={"A": 2})
    assert decided.finished and decided.association.formation == "A"
    assert decided.decided[0].detail.startswith("GLR ")


@pytest.mark.parametrize(
    ("allocation", "folded", "flying", "expected"),
    [("blocks", 27, 0, 3), ("blocks", 20, 0, 10), ("top-two", 26, 2, 2), ("top-two", 28, 2, 0)],
)
def test_never_schedules_beyond_the_budget(allocation, folded, flying, expected) -> None:
    policy = DecisionPolicy(max_games=30, block_games=5, allocation=allocation, rule="glr")
    half = folded // 2
    arms = {"A": counts(half, 0.2), "B": counts(folded - half, 0.2)}
    result = plan(arms, policy, in_flight={"A": flying} if flying else {}, capacity=10)
    assert len(result.schedule) == expected
    assert folded + flying + len(result.schedule) <= 30


def test_budget_reached_ranks_by_mean_then_variance() -> None:
    policy = DecisionPolicy(max_games=3)
    # Equal posterior means (0.25); B has the smaller variance.
    arms = {"A": ArmCounts(1, 36, 8), "B": ArmCounts(1, 76, 18), "C": ArmCounts(1, 36, 6)}
    result = plan(arms, policy)
    assert result.finished and result.association.reason == "budget reached"
    assert result.association.ranking == ("B", "A", "C")
    assert result.association.games == 3
    assert result.association.ratio == pytest.approx(1.0)
    assert plan(arms, policy, in_flight={"A": 1}).finished is False


def test_equal_verdict_names_the_lower_variance_formation_better() -> None:
    policy = DecisionPolicy(rope=(-0.05, 0.05))
    arms = {"A": ArmCounts(60, 3000, 1500), "B": ArmCounts(60, 3000, 600)}
    other = {"A": ArmCounts(60, 3000, 1500), "B": ArmCounts(60, 3000, 1480)}
    assert plan(arms, policy).decided[0].verdict == "greater"
    verdict = plan(other, policy).decided[0]
    assert verdict.verdict == "equal"
    assert (verdict.better, verdict.worse) == ("B", "A")  # 0.493 is further from 1/2


def test_ranking_goal_uses_transitivity_and_finishes_when_all_pairs_settled() -> None:
    policy = DecisionPolicy(goal="ranking")
    old = (
        PairVerdict("A", "B", "greater", "x"),
        PairVerdict("B", "C", "greater", "y"),
    )
    arms = {"A": counts(1, 0.2), "B": counts(1, 0.2), "C": counts(1, 0.2)}
    result = plan(arms, policy, decided=old)
    assert result.finished and result.association.ranking == ("A", "B", "C")
    assert result.decided == old  # A > C was implied, never compared
    open_ = plan(arms, policy, decided=old[:1])
    assert not open_.finished
    assert {f.formation for f in open_.formations if f.status == "active"} == {"A", "B", "C"}


def test_planner_finds_the_best_formation_in_a_simulated_campaign() -> None:
    rng = np.random.default_rng(11)
    truth = {"A": 0.30, "B": 0.22, "C": 0.15}
    for policy in (DecisionPolicy(), DecisionPolicy(rule="glr", allocation="top-two")):
        arms = dict.fromkeys(truth, ZERO)
        decided: tuple = ()
        for _ in range(500):
            result = plan(arms, policy, decided=decided, seed=int(rng.integers(1 << 30)))
            decided = result.decided
            if result.finished:
                break
            for name in result.schedule:
                c = arms[name]
                k = int(rng.binomial(37, truth[name]))
                arms[name] = ArmCounts(c.games + 1, c.n + 37, c.k + k)
        assert result.finished and result.association.formation == "A"
        assert result.association.reason == "decided"
        assert result.association.ratio > 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(arms={}), "at least one formation"),
        (dict(arms={"A": ArmCounts(1, 3, 4)}), "k <= n"),
        (dict(arms={"A": ArmCounts(-1, 0, 0)}), "games >= 0"),
        (dict(arms={"A": ArmCounts(1, 3.5, 1)}), "integers"),
        (dict(arms={"A": ZERO}, in_flight={"Z": 1}), "unknown formation"),
        (dict(arms={"A": ZERO}, in_flight={"A": -1}), ">= 0"),
        (
            dict(arms={"A": ZERO, "B": ZERO}, decided=(PairVerdict("A", "Z", "greater", ""),)),
            "unknown",
        ),
        (
            dict(arms={"A": ZERO, "B": ZERO}, decided=(PairVerdict("A", "B", "less", ""),)),
            "'greater' or 'equal'",
        ),
        (dict(arms={"A": ZERO}, capacity=-1), "capacity"),
    ],
)
def test_bad_input_is_refused_with_a_clear_error(kwargs, message) -> None:
    with pytest.raises(InvalidInputError, match=message):
        plan(**kwargs)


@pytest.mark.parametrize("allocation", ["blocks", "top-two"])
def test_one_formation_left_by_blocking_is_blocked_not_decided(allocation: str) -> None:
    """F1's games fail against every opponent: F2 alone has beaten nobody. While F2's
    games are in flight the cluster waits (and schedules none); once they settled, it
    ends as 'blocked', naming F2 if F2 could be played."""
    policy = DecisionPolicy(allocation=allocation)
    arms = {"F1": ZERO, "F2": ZERO}
    waiting = plan_cluster(
        "c1", arms, {"F2": 2}, (), policy, np.random.default_rng(0), 8, blocked={"F1"}
    )
    assert not waiting.finished and waiting.schedule == ()
    played = {"F1": ZERO, "F2": counts(2, 0.3)}
    done = plan_cluster("c1", played, {}, (), policy, np.random.default_rng(0), 8, blocked={"F1"})
    assert done.finished and done.association.reason == "blocked"
    assert done.association.formation == "F2"
    both = plan_cluster(
        "c1", arms, {}, (), policy, np.random.default_rng(0), 8, blocked={"F1", "F2"}
    )
    assert both.finished and both.association.reason == "blocked"
    three = {"F1": ZERO, "F2": counts(60, 0.40), "F3": counts(60, 0.10)}
    decided = plan_cluster("c1", three, {}, (), policy, np.random.default_rng(0), 8, blocked={"F1"})
    assert decided.finished and decided.association.reason == "decided"
    assert decided.association.formation == "F2"
