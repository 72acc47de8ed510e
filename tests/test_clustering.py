"""From logs to distributions to clusters: corner extraction, pooling, linkage, files, CLI."""

from __future__ import annotations

import csv
import itertools
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cornerfarm.common.errors import ConfigError, InvalidInputError
from cornerfarm.common.opponents import clustering as clustering_module
from cornerfarm.common.opponents.clustering import (
    cluster_teams,
    distance_matrix,
    dump_clusters,
    load_clusters,
    write_distance_csv,
)
from cornerfarm.common.opponents.distance import Distance, TeamMetric
from cornerfarm.common.opponents.distributions import (
    TeamDistribution,
    collect,
    defended_corners,
)
from cornerfarm.common.opponents.emd import GroundDistance
from cornerfarm.common.opponents.partition import default_partition
from cornerfarm.common.opponents.positions import compress_team, pooled
from cornerfarm.common.opponents.rcglog import read_log

from .rcgfixtures import StagedCorner, write_log
from .test_rcglog import needs_real_logs, rcg_dir

PARTITION = default_partition()
GROUND = PARTITION.ground_distance()
BLOCKS = TeamMetric(Distance.BLOCKS, PARTITION)

PACKED = [(51.0, -3.0 + k * 0.6) for k in range(9)] + [(10.0, 0.0), (12.0, 5.0)]
"""A defence packed in the goal area: 9 players in C3/C4, 2 left up (rest)."""
HIGH = [(41.0, y) for y in (-16.0, -13.0, -6.0, -3.0, 3.0, 6.0, 13.0, 16.0, -4.5)] + [
    (51.0, -4.5),
    (10.0, 0.0),
]
"""A line across the penalty area, no player within 1.5 m of a block edge."""


def block_counts(points: list[tuple[float, float]]) -> list[float]:
    return PARTITION.counts(points).tolist()


# --- corner extraction and pooling ------------------------------------------------------


@pytest.mark.parametrize(
    ("kicking", "far_side"), [("l", False), ("l", True), ("r", False), ("r", True)]
)
def test_every_corner_is_mirrored_to_the_canonical_one(
    tmp_path: Path, kicking: str, far_side: bool
) -> None:
    path = write_log(tmp_path / "g.rcg", [StagedCorner(PACKED, kicking, far_side)])
    (corner,) = defended_corners(read_log(path))
    assert corner.defender == ("Defend" if kicking == "l" else "Attack")
    got = sorted(corner.positions)
    assert [c for p in got for c in p] == pytest.approx([c for p in sorted(PACKED) for c in p])


@pytest.mark.parametrize(
    ("ends_with", "taken"),
    [("play_on", True), ("foul_charge_r", False), ("corner_kick_l", False), ("drop_ball", False)],
)
def test_only_corners_that_are_kicked_count(tmp_path: Path, ends_with: str, taken: bool) -> None:
    path = write_log(tmp_path / "g.rcg", [StagedCorner(PACKED, ends_with=ends_with)])
    assert len(list(defended_corners(read_log(path)))) == (1 if taken else 0)


def test_the_set_up_is_the_last_frame_before_the_kick(tmp_path: Path) -> None:
    path = write_log(tmp_path / "g.rcg", [StagedCorner(PACKED, setup_frames=6)])
    result = collect([path], PARTITION)
    (team,) = result.teams
    assert team.distribution == pytest.approx(block_counts(PACKED))


def test_teams_pool_their_corners_across_logs(tmp_path: Path) -> None:
    one = write_log(tmp_path / "a.rcg", [StagedCorner(PACKED)] * 3, right="Z")
    two = write_log(
        tmp_path / "b.rcg.gz", [StagedCorner(HIGH, kicking="r")], left="Z", right="Y",
        compress=True,
    )  # fmt: skip
    three = write_log(tmp_path / "c.json", [StagedCorner(PACKED)], right="Y", version="json")
    result = collect([one, two, three], PARTITION)
    by_name = {t.name: t for t in result.teams}
    assert set(by_name) == {"Y", "Z"}
    assert by_name["Z"].corners == 4
    expected = (3 * np.array(block_counts(PACKED)) + block_counts(HIGH)) / 4
    assert by_name["Z"].distribution == pytest.approx(expected.tolist())
    assert sum(by_name["Z"].distribution) == pytest.approx(11.0)
    assert by_name["Z"].logs == (str(one), str(two))
    assert [(u.name, u.reason) for u in result.unplaced] == [
        ("Attack", "no defended corner kicks in 2 logs")
    ]


def test_fewer_defenders_are_scaled_to_eleven(tmp_path: Path) -> None:
    path = write_log(tmp_path / "g.rcg", [StagedCorner(PACKED, disabled=(10, 11))])
    (team,) = collect([path], PARTITION).teams
    assert sum(team.distribution) == pytest.approx(11.0)
    assert team.distribution[-1] == 0.0
    assert team.distribution[PARTITION.names.index("C3")] == pytest.approx(6 * 11 / 9)


def test_a_bad_log_is_reported_and_the_others_are_used(tmp_path: Path) -> None:
    write_log(tmp_path / "good.rcg", [StagedCorner(PACKED)])
    bad = write_log(tmp_path / "bad.rcg", [StagedCorner(HIGH)], right="Other")
    lines = bad.read_text().splitlines(keepends=True)
    bad.write_text("".join([*lines[:9], "\x01\x02 noise\n", *lines[10:]]))
    result = collect([tmp_path], PARTITION)
    assert [t.name for t in result.teams] == ["Defend"]
    assert result.logs_read == 1
    (problem,) = result.problems
    assert problem.source == str(bad)
    assert f"{bad}:10: expected a (...) record" in problem.message


# --- distance matrix and clusters -------------------------------------------------------


def team(name: str, points: list[tuple[float, float]], corners: int = 10) -> TeamDistribution:
    support = compress_team(pooled([points]))
    return TeamDistribution(
        name,
        corners,
        tuple(block_counts(points)),
        positions=tuple((float(x), float(y)) for x, y in support.points),
        position_error=support.error,
    )


def jitter(points: list[tuple[float, float]], seed: int, size: float) -> list[tuple[float, float]]:
    rng = random.Random(seed)
    return [(x + rng.uniform(-size, size), y + rng.uniform(-size, size)) for x, y in points]


GROUPS = {
    "packed": PACKED,
    "high": HIGH,
    "wide": [(28.0, y) for y in (-28.0, -24.0, -15.0, -12.0, -5.0, 5.0, 12.0, 15.0, 26.0)]
    + [(51.0, -2.0), (51.0, 2.0)],
}


def grouped_teams(per_group: int = 4) -> list[TeamDistribution]:
    return [
        team(f"{group}{k}", jitter(points, seed=10 * g + k, size=1.0))
        for g, (group, points) in enumerate(GROUPS.items())
        for k in range(per_group)
    ]


def test_the_matrix_is_exactly_symmetric_with_pairwise_emd() -> None:
    teams = grouped_teams()
    matrix = distance_matrix(teams, BLOCKS)
    assert np.array_equal(matrix, matrix.T)
    assert np.all(np.diag(matrix) == 0)
    solver = GroundDistance(GROUND)
    for i, j in itertools.combinations(range(len(teams)), 2):
        assert matrix[i, j] == solver.emd(teams[i].distribution, teams[j].distribution)


@pytest.mark.parametrize("kind", list(Distance))
def test_the_matrix_in_processes_equals_the_serial_one(
    monkeypatch: pytest.MonkeyPatch, kind: Distance
) -> None:
    teams = grouped_teams(per_group=5)
    metric = TeamMetric(kind, PARTITION)
    serial = distance_matrix(teams, metric)
    monkeypatch.setattr(clustering_module, "PARALLEL_MIN_PAIRS", 1)
    parallel = distance_matrix(teams, metric, workers=2)
    assert np.array_equal(serial, parallel)


def test_well_separated_groups_become_clusters_named_by_size() -> None:
    teams = grouped_teams()[:-1]  # 'wide' has one team fewer
    result = cluster_teams(teams, PARTITION, threshold=3.0)
    groups = [
        sorted({name.rstrip("0123456789") for name in c.team_names})
        for c in result.clusters.clusters
    ]
    assert groups == [["high"], ["packed"], ["wide"]]
    assert [c.name for c in result.clusters.clusters] == ["c1", "c2", "c3"]
    assert [len(c.teams) for c in result.clusters.clusters] == [4, 4, 3]


@pytest.mark.parametrize("threshold", [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 100.0])
def test_complete_linkage_keeps_every_pair_within_the_threshold(threshold: float) -> None:
    teams = grouped_teams()
    result = cluster_teams(teams, PARTITION, threshold=threshold)
    index = {name: i for i, name in enumerate(result.names)}
    for cluster in result.clusters.clusters:
        for a, b in itertools.combinations(cluster.team_names, 2):
            assert result.matrix[index[a], index[b]] <= threshold + 1e-12
    if threshold >= 100.0:
        assert len(result.clusters.clusters) == 1


def test_clusters_do_not_depend_on_input_order() -> None:
    teams = grouped_teams()
    first = cluster_teams(teams, PARTITION, threshold=2.0).clusters
    shuffled = teams[:]
    random.Random(5).shuffle(shuffled)
    assert cluster_teams(shuffled, PARTITION, threshold=2.0).clusters == first


def test_one_team_is_one_cluster_and_none_is_an_error() -> None:
    result = cluster_teams([team("solo", PACKED)], PARTITION)
    assert [c.team_names for c in result.clusters.clusters] == [("solo",)]
    with pytest.raises(InvalidInputError, match="no team with defended corner kicks"):
        cluster_teams([], PARTITION)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"threshold": -1.0}, "threshold"), ({"method": "ward"}, "method must be one of")],
)
def test_bad_settings_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        cluster_teams(grouped_teams(), PARTITION, **kwargs)


# --- the clusters file and the CSV ------------------------------------------------------


def test_clusters_file_round_trip(tmp_path: Path) -> None:
    result = cluster_teams(grouped_teams(), PARTITION, threshold=3.0)
    path = tmp_path / "clusters.yaml"
    dump_clusters(result.clusters, path)
    loaded = load_clusters(path)
    assert loaded.partition == PARTITION
    assert (loaded.threshold, loaded.method) == (3.0, "complete")
    assert [c.team_names for c in loaded.clusters] == [
        c.team_names for c in result.clusters.clusters
    ]
    for before, after in zip(result.clusters.clusters, loaded.clusters, strict=True):
        for t0, t1 in zip(before.teams, after.teams, strict=True):
            assert (t1.corners, t1.distribution) == (t0.corners, t0.distribution)


def _clusters_text(tmp_path: Path) -> dict:
    result = cluster_teams(grouped_teams(), PARTITION, threshold=3.0)
    dump_clusters(result.clusters, tmp_path / "c.yaml")
    return yaml.safe_load((tmp_path / "c.yaml").read_text())


@pytest.mark.parametrize(
    ("mutate", "key", "message"),
    [
        (lambda d: d["clusters"][0]["teams"][1].update(distribution=[1.0] * 18),
         "clusters[0].teams[1].distribution", "expected 19 numbers"),
        (lambda d: d["clusters"][1]["teams"][0]["distribution"].__setitem__(0, 5.0),
         "clusters[1].teams[0].distribution", "summing to 11"),
        (lambda d: d["clusters"][1]["teams"].append(d["clusters"][0]["teams"][0]),
         "clusters[1].teams[4]", "listed twice"),
        (lambda d: d.update(method="ward"), "method", "expected one of"),
        (lambda d: d.update(colour=1), "colour", "unknown key"),
        (lambda d: d.update({1: "a", "foo": "b"}), "foo", "unknown key"),  # keys of two kinds
        (lambda d: d["clusters"][0]["teams"][0].update({2: "a", "bar": "b"}), "bar",
         "unknown key"),
        (lambda d: d["clusters"][0].update(name=d["clusters"][1]["name"]),
         "clusters[1].name", "expected a new"),
        (lambda d: d["partition"]["blocks"][0].update(x=[50, 20]), "partition.blocks[0]",
         "x0 < x1"),
    ],
)  # fmt: skip
def test_a_bad_clusters_file_names_file_and_key(
    tmp_path: Path, mutate, key: str, message: str
) -> None:
    data = _clusters_text(tmp_path)
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as info:
        load_clusters(path)
    assert any(str(path) in p and key in p and message in p for p in info.value.problems), (
        info.value.problems
    )


def test_distance_csv(tmp_path: Path) -> None:
    result = cluster_teams(grouped_teams(), PARTITION)
    write_distance_csv(tmp_path / "d.csv", result.names, result.matrix)
    rows = list(csv.reader((tmp_path / "d.csv").open()))
    assert rows[0] == ["team", *result.names]
    values = np.array([[float(v) for v in row[1:]] for row in rows[1:]])
    assert values == pytest.approx(result.matrix, abs=1e-6)


# --- the command ------------------------------------------------------------------------


def run_cli(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip


def test_cluster_command_writes_every_output(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    write_log(logs / "1.rcg", [StagedCorner(PACKED)] * 2, right="PackA")
    write_log(logs / "2.rcg", [StagedCorner(jitter(PACKED, 1, 0.3))] * 2, right="PackB")
    write_log(
        logs / "3.rcg.gz", [StagedCorner(HIGH, "r")] * 2, left="High", right="Attack",
        compress=True,
    )  # fmt: skip
    broken = write_log(logs / "4.rcg", [StagedCorner(HIGH)], right="Broken")
    lines = broken.read_text().splitlines(keepends=True)
    broken.write_text("".join([*lines[:12], "garbage\n", *lines[12:]]))
    cut = write_log(logs / "5.rcg", [StagedCorner(HIGH)] * 2, right="Cut")
    text = cut.read_text()
    cut.write_text(text[: text.rindex("play_on") - 3])  # its second kick not yet written
    result = run_cli("cluster", logs, "--out", "out/c.yaml", "--plot", "plots", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"{broken}:13: expected a (...) record" in result.stderr
    assert f"{cut}:" in result.stderr and "read up to its last complete record" in result.stderr
    assert "1 skipped" in result.stdout
    assert "not clustered: Attack (no defended corner kicks in 4 logs)" in result.stdout
    loaded = load_clusters(tmp_path / "out" / "c.yaml")
    assert [c.team_names for c in loaded.clusters] == [("Cut", "High"), ("PackA", "PackB")]
    assert [t.corners for t in loaded.clusters[0].teams] == [1, 2]
    assert [u.name for u in loaded.unplaced] == ["Attack"]
    assert (tmp_path / "out" / "distances.csv").read_text().startswith("team,Cut,High,PackA")
    assert loaded.distance == "positions" and loaded.support == 132
    for png in ("dendrogram.png", "distances.png", "partition.png"):
        assert (tmp_path / "plots" / png).read_bytes()[:4] == b"\x89PNG"


def test_cluster_command_fails_clearly_without_any_corner(tmp_path: Path) -> None:
    write_log(tmp_path / "g.rcg", [StagedCorner(PACKED, ends_with="foul_charge_r")])
    result = run_cli("cluster", "g.rcg", cwd=tmp_path)
    assert result.returncode == 1
    assert "no team with defended corner kicks" in result.stderr


@needs_real_logs
def test_real_logs_separate_the_three_defences() -> None:
    result = collect([rcg_dir()], PARTITION)  # type: ignore[list-item]
    by_name = {t.name: t for t in result.teams}
    if not {"ZoneA", "ManA", "HighA"} <= set(by_name):
        pytest.skip("the trainer logs are not all there")
    assert by_name["ZoneA"].corners == 74  # pooled from two logs, one per side
    assert by_name["ManA"].corners == by_name["HighA"].corners == 37
    clusters = cluster_teams(result.teams, PARTITION, threshold=3.0).clusters
    homes = {clusters.cluster_of(name) for name in ("ZoneA", "ManA", "HighA")}
    assert None not in homes
    assert len(homes) == 3
    assert "Attack" in [u.name for u in result.unplaced]


def test_a_log_with_positions_that_are_no_numbers_is_named_and_the_others_are_used(
    tmp_path: Path,
) -> None:
    """NaN, infinity or a position far off any pitch: that log is skipped and named (its
    transport costs could not be computed); a corner with no defender on the field is
    skipped alone (it would pull the team's mean towards nobody)."""
    good = [(40.0 + i, -20.0 + 2 * i) for i in range(10)]
    write_log(tmp_path / "ok.rcg", [StagedCorner(good)], right="Good")
    for name, value in (("nan", float("nan")), ("inf", float("inf")), ("far", 1e160)):
        write_log(tmp_path / f"{name}.rcg", [StagedCorner([(value, 1.0), *good[1:]])], right="Bad")
    write_log(
        tmp_path / "empty.rcg",
        [StagedCorner(good, disabled=tuple(range(1, 12))), StagedCorner(good)],
        right="Half",
    )
    collection = collect([tmp_path], default_partition())
    assert sorted(p.source.rsplit("/", 1)[1] for p in collection.problems) == [
        "far.rcg", "inf.rcg", "nan.rcg",
    ]  # fmt: skip
    assert all("not a number on or near the pitch" in p.message for p in collection.problems)
    teams = {t.name: t for t in collection.teams}
    assert set(teams) == {"Good", "Half"}
    assert teams["Half"].corners == 1 and sum(teams["Half"].distribution) == pytest.approx(11)


def test_a_failed_cluster_run_leaves_the_previous_outputs_as_they_were(tmp_path: Path) -> None:
    write_log(tmp_path / "1.rcg", [StagedCorner(PACKED)] * 2, right="PackA")
    write_log(tmp_path / "2.rcg", [StagedCorner(HIGH)] * 2, right="High")
    assert run_cli("cluster", "1.rcg", "2.rcg", "--out", "c.yaml", cwd=tmp_path).returncode == 0
    before = (tmp_path / "c.yaml").read_bytes()
    (tmp_path / "blocker").write_text("a file where a directory would go")
    result = run_cli(
        "cluster", "1.rcg", "--out", "c.yaml", "--matrix", "blocker/d.csv", "--force",
        cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode != 0 and "blocker" in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert (tmp_path / "c.yaml").read_bytes() == before  # not the one-team file
    assert not list(tmp_path.glob(".*.part"))
