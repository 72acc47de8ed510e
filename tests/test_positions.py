"""The partition-free distance: compression, its stated error, the metric, the solvers."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.common.opponents.clustering import cluster_teams
from cornerfarm.common.opponents.distance import Distance, TeamMetric, w1, w1_exact
from cornerfarm.common.opponents.distributions import (
    DefendedCorner,
    TeamDistribution,
    collect,
    defended_corners,
)
from cornerfarm.common.opponents.emd import GroundDistance, emd_linprog, is_metric
from cornerfarm.common.opponents.partition import Block, Partition, default_partition
from cornerfarm.common.opponents.positions import (
    SUPPORT_POINTS,
    Pooled,
    compress,
    compress_team,
    pooled,
)
from cornerfarm.common.opponents.rcglog import read_log

from .test_rcglog import needs_real_logs, rcg_dir

PARTITION = default_partition()
HIGH_LINE = [(36.5, y) for y in (-16.0, -12.0, -8.0, -4.0, 0.0, 4.0, 8.0, 12.0)] + [
    (51.0, -4.0),
    (44.0, -10.0),
    (12.0, 0.0),
]
"""A line 0.5 m goal-side of the penalty-area edge (x = 36), the default partition's."""


def corners_of(
    base: list[tuple[float, float]], count: int, seed: int, spread: float = 1.0
) -> list[list[tuple[float, float]]]:
    rng = np.random.default_rng(seed)
    return [
        [(x + rng.normal(0, spread), y + rng.normal(0, spread)) for x, y in base]
        for _ in range(count)
    ]


def team_of(name: str, corners: list[list[tuple[float, float]]]) -> TeamDistribution:
    support = compress_team(pooled(corners, [list(range(1, len(c) + 1)) for c in corners]))
    counts = np.mean([PARTITION.counts(c) for c in corners], axis=0)
    return TeamDistribution(
        name,
        len(corners),
        tuple(counts),
        (),
        tuple(map(tuple, support.points)),
        support.error,
    )


def shifted(corners: list[list[tuple[float, float]]], dx: float, dy: float) -> list:
    return [[(x + dx, y + dy) for x, y in c] for c in corners]


def real_teams() -> dict[str, Pooled]:
    folder = rcg_dir()
    assert folder is not None
    teams: dict[str, list[DefendedCorner]] = {}
    for path in sorted(folder.glob("*.rcg*")):
        for corner in defended_corners(read_log(path)):
            teams.setdefault(f"{path.name}:{corner.defender}", []).append(corner)
    return {
        name: pooled([c.positions for c in cs], [c.players for c in cs])
        for name, cs in teams.items()
    }


# --- no block edge splits a defence -----------------------------------------------------


@pytest.mark.parametrize(("dx", "dy"), [(-1.0, 0.0), (-2.0, 0.0), (0.7, -0.7), (0.0, 3.0)])
def test_a_defence_shifted_by_d_metres_is_d_from_itself(dx: float, dy: float) -> None:
    corners = corners_of(HIGH_LINE, 5, seed=1)
    a, b = team_of("a", corners), team_of("b", shifted(corners, dx, dy))
    d = float(np.hypot(dx, dy))
    assert TeamMetric(Distance.POSITIONS, PARTITION).between(a, b) == pytest.approx(d, abs=1e-9)


def test_blocks_split_the_same_shift_that_positions_do_not() -> None:
    corners = corners_of(HIGH_LINE, 5, seed=1, spread=0.1)
    a, b = team_of("a", corners), team_of("b", shifted(corners, -1.0, 0.0))
    blocks = TeamMetric(Distance.BLOCKS, PARTITION).between(a, b)
    assert blocks > 2.0  # the line crossed x = 36: its players moved to other blocks' centres
    assert TeamMetric(Distance.POSITIONS, PARTITION).between(a, b) == pytest.approx(1.0)


def test_clusters_by_positions_do_not_depend_on_the_partition() -> None:
    teams = [
        team_of(f"h{k}", shifted(corners_of(HIGH_LINE, 4, seed=k), -k * 0.7, 0)) for k in range(4)
    ]
    other = Partition((Block("all", -60.0, 60.0, -40.0, 40.0),), (0.0, 0.0))
    first = cluster_teams(teams, PARTITION, threshold=3.0)
    second = cluster_teams(teams, other, threshold=3.0)
    assert np.array_equal(first.matrix, second.matrix)
    assert [c.team_names for c in first.clusters.clusters] == [("h0", "h1", "h2", "h3")]


# --- the compression and its stated error -----------------------------------------------


@pytest.mark.parametrize("count", [1, 2, 3, 4, 6, 12])
def test_whole_players_per_cell_are_represented_exactly(count: int) -> None:
    support = compress_team(
        pooled(corners_of(HIGH_LINE, count, seed=count), [range(1, 12)] * count)
    )
    assert support.error == pytest.approx(0.0, abs=1e-9)
    assert len(support.points) == SUPPORT_POINTS


@pytest.mark.parametrize(("count", "players"), [(5, 11), (7, 11), (3, 10), (37, 11)])
def test_the_stated_error_bounds_the_true_compression_error(count: int, players: int) -> None:
    corners = [c[:players] for c in corners_of(HIGH_LINE, count, seed=count, spread=2.0)]
    team = pooled(corners, [range(1, players + 1)] * count)
    support = compress_team(team)
    uniform = np.full(len(support.points), 1.0 / len(support.points))
    true = w1_exact(team.points, team.weights, support.points, uniform)
    assert true <= support.error + 1e-9
    assert support.error > 0.0


def test_corners_short_of_players_are_compressed_across_players() -> None:
    corners = [corners_of(HIGH_LINE, 1, seed=1)[0], corners_of(HIGH_LINE, 1, seed=2)[0][:10]]
    team = pooled(corners, [range(1, 12), range(1, 11)])
    assert team.weights.sum() == pytest.approx(1.0)
    assert team.weights[0] == pytest.approx(1 / 22) and team.weights[-1] == pytest.approx(1 / 20)
    support = compress_team(team)
    uniform = np.full(SUPPORT_POINTS, 1 / SUPPORT_POINTS)
    assert w1_exact(team.points, team.weights, support.points, uniform) <= support.error + 1e-9


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: pooled([]), "no defended corner kick"),
        (lambda: pooled([[(1.0, 2.0)]], [[1, 2]]), "uniform number"),
        (lambda: compress(np.zeros((2, 2)), np.array([1.0]), 4), "as many"),
        (lambda: compress(np.array([[np.nan, 0.0]]), np.array([1.0]), 4), "finite"),
        (lambda: compress(np.zeros((1, 2)), np.array([1.0]), 0), "at least one point"),
    ],
)
def test_bad_input_is_refused(call, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        call()


# --- exact solvers agree, and the distance is a metric on real logs ---------------------


def test_the_assignment_agrees_with_an_independent_lp_solver() -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        a, b = rng.normal(0, 10, (40, 2)), rng.normal(3, 8, (40, 2))
        uniform = np.full(40, 1 / 40)
        assert w1(a, b) == pytest.approx(w1_exact(a, uniform, b, uniform), abs=1e-7)


def test_supports_of_different_sizes_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="same size"):
        w1(np.zeros((3, 2)), np.zeros((4, 2)))


@needs_real_logs
def test_on_real_logs_the_distance_is_a_metric_within_its_stated_error() -> None:
    teams = real_teams()
    high = next(t for name, t in teams.items() if name.endswith("HighA"))
    teams["HighA moved 2 m"] = Pooled(high.points - [2.0, 0.0], high.weights, high.players)
    supports = {name: compress_team(t) for name, t in teams.items()}
    names = sorted(supports)
    d = {(a, b): w1(supports[a].points, supports[b].points) for a in names for b in names}
    for a in names:
        assert d[a, a] == pytest.approx(0.0, abs=1e-9)
    for a, b, c in itertools.permutations(names, 3):
        assert d[a, b] == pytest.approx(d[b, a], abs=1e-9)
        assert d[a, c] <= d[a, b] + d[b, c] + 1e-9
    assert d["HighA moved 2 m", next(n for n in names if n.endswith(":HighA"))] == pytest.approx(
        2.0
    )
    # Against the uncompressed distance on the pairs HiGHS solves quickly.
    small = [n for n in names if len(teams[n].points) <= 50]
    for a, b in itertools.product(small, names):
        if a == b:
            continue
        exact = w1_exact(teams[a].points, teams[a].weights, teams[b].points, teams[b].weights)
        assert abs(exact - d[a, b]) <= supports[a].error + supports[b].error + 1e-7


@needs_real_logs
def test_real_teams_from_collect_carry_their_positions(tmp_path: Path) -> None:
    result = collect([rcg_dir()], PARTITION)  # type: ignore[list-item]
    for team in result.teams:
        assert len(team.positions) == SUPPORT_POINTS
        assert team.position_error >= 0.0


# --- the block EMD's ground distance ------------------------------------------------------


def test_a_ground_distance_that_is_no_metric_is_solved_in_full() -> None:
    ground = np.array([[0.0, 1.0, 5.0], [1.0, 0.0, 1.0], [5.0, 1.0, 0.0]])  # 5 > 1 + 1
    assert not is_metric(ground)
    assert is_metric(PARTITION.ground_distance())
    solver = GroundDistance(ground)
    a, b = [1.0, 1.0, 0.0], [0.0, 1.0, 1.0]
    assert solver.emd(a, b) == pytest.approx(emd_linprog(a, b, ground))
    assert solver.emd(a, b) == pytest.approx(1.0)  # via the middle block: 2 units of 1 each
