"""The Selector: the pure placement, the database reader, and `cornerfarm select`."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from cornerfarm.common.campaign.loader import load_campaign
from cornerfarm.common.errors import SelectionError, StoreError
from cornerfarm.common.messages import SelectQuery
from cornerfarm.common.opponents.clustering import cluster_teams, dump_clusters
from cornerfarm.common.opponents.distance import Distance, TeamMetric
from cornerfarm.common.opponents.distributions import TeamDistribution, collect
from cornerfarm.common.opponents.emd import GroundDistance
from cornerfarm.common.opponents.partition import Block, Partition, default_partition
from cornerfarm.common.stats.association import Association, AssociationReason
from cornerfarm.coordinator.schema import SCHEMA as STORE_SCHEMA
from cornerfarm.coordinator.store import Store
from cornerfarm.selector.data import read_db, select, select_query
from cornerfarm.selector.placement import Member, Placement, place

from .rcgfixtures import StagedCorner, write_log

PARTITION = default_partition()
BLOCKS = TeamMetric(Distance.BLOCKS, PARTITION)
PACKED = [(51.0, -3.0 + k * 0.6) for k in range(9)] + [(10.0, 0.0), (12.0, 5.0)]
HIGH = [(41.0, y) for y in (-16.0, -13.0, -6.0, -3.0, 3.0, 6.0, 13.0, 16.0, -4.5)] + [
    (51.0, -4.5),
    (10.0, 0.0),
]
NEAR_PACKED = [(x - 0.5, y + 0.3) for x, y in PACKED]


def counts(points: list[tuple[float, float]]) -> tuple[float, ...]:
    return tuple(PARTITION.counts(points).tolist())


MEMBERS = (
    Member("PackA", "c1", counts(PACKED), 37),
    Member("PackB", "c1", counts([(x, y + 0.4) for x, y in PACKED]), 37),
    Member("HighA", "c2", counts(HIGH), 37),
    Member("NoLog", "c3", None, None),
)
ASSOCIATIONS = (  # c3 is not decided yet: no association
    Association("c1", "F2", 0.22, (0.20, 0.24), 1.73, 600, AssociationReason.DECIDED, ("F2",)),
    Association("c2", "F1", 0.49, (0.47, 0.51), None, 300, AssociationReason.BUDGET, ("F1",)),
)
FORMATIONS = {
    "F1": {"name": "F1", "formation_dir": "formations/F1"},
    "F2": {"name": "F2", "formation_file": "formations/F2.conf"},
}


# --- the pure core ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("team", "cluster", "formation", "path", "hdi"),
    [
        ("PackA", "c1", "F2", "formations/F2.conf", (0.20, 0.24)),
        ("HighA", "c2", "F1", "formations/F1", (0.47, 0.51)),
    ],
)
def test_a_known_team_gets_its_clusters_formation(
    team: str, cluster: str, formation: str, path: str, hdi: tuple[float, float]
) -> None:
    got = place(team, None, MEMBERS, ASSOCIATIONS, FORMATIONS, BLOCKS)
    assert (got.cluster, got.formation, got.formation_path, got.hdi) == (
        cluster,
        formation,
        path,
        hdi,
    )
    assert got.placed_by is Placement.KNOWN
    assert got.distance is None


def test_an_unknown_team_joins_the_cluster_nearest_on_average() -> None:
    observed = TeamDistribution("New", 5, counts(NEAR_PACKED))
    got = place("New", observed, MEMBERS, ASSOCIATIONS, FORMATIONS, BLOCKS)
    g = GroundDistance(PARTITION.ground_distance())
    to_c1 = np.mean([g.emd(observed.distribution, m.distribution) for m in MEMBERS[:2]])
    to_c2 = g.emd(observed.distribution, MEMBERS[2].distribution)
    assert got.placed_by is Placement.NEAREST
    assert (got.cluster, got.formation, got.corners) == ("c1", "F2", 5)
    assert got.distance == pytest.approx(to_c1)
    assert got.candidates == (("c1", pytest.approx(to_c1)), ("c2", pytest.approx(to_c2)))
    assert (got.mean, got.ratio, got.status, got.reason) == (0.22, 1.73, "best", "decided")


@pytest.mark.parametrize(
    ("team", "observed", "message"),
    [
        ("Stranger", None, "unknown team 'Stranger'"),
        ("Empty", TeamDistribution("Empty", 0, (0.0,) * 19), "defends no corner kick"),
        ("Short", TeamDistribution("Short", 3, (11.0,)), "the partition has 19 blocks"),
        ("NoLog", None, "cluster 'c3', which has no associated formation yet"),
    ],
)
def test_teams_that_cannot_be_placed(team: str, observed, message: str) -> None:
    with pytest.raises(SelectionError, match=message):
        place(team, observed, MEMBERS, ASSOCIATIONS, FORMATIONS, BLOCKS)


@pytest.mark.parametrize(("threshold", "beyond"), [(None, False), (0.1, True), (50.0, False)])
def test_a_placement_beyond_the_clustering_threshold_is_flagged(
    threshold: float | None, beyond: bool
) -> None:
    observed = TeamDistribution("New", 5, counts(NEAR_PACKED))
    got = place("New", observed, MEMBERS, ASSOCIATIONS, FORMATIONS, BLOCKS, threshold)
    assert got.beyond_threshold is beyond
    assert ("farther than the clustering threshold" in got.describe()) is beyond


def test_the_nearest_cluster_needs_an_association() -> None:
    members = (Member("Lone", "c3", counts(PACKED)), *MEMBERS[2:3])
    observed = TeamDistribution("New", 2, counts(PACKED))
    with pytest.raises(SelectionError, match=r"cluster 'c3', which has no associated formation"):
        place("New", observed, members, ASSOCIATIONS, FORMATIONS, BLOCKS)


# --- the database and the command -------------------------------------------------------


def make_db(
    path: Path,
    members=MEMBERS,
    partition: Partition | None = None,
    threshold: float | None = None,
) -> Path:
    """A campaign database of the store's layout holding these teams and associations."""
    with sqlite3.connect(path) as db:
        db.executescript(STORE_SCHEMA)
        db.executemany(
            "INSERT INTO formations VALUES (?, ?, ?)",
            [(name, i, json.dumps(spec)) for i, (name, spec) in enumerate(FORMATIONS.items())],
        )
        db.executemany(
            "INSERT INTO opponents (name, cluster, position, spec, distribution, corners)"
            " VALUES (?, ?, ?, '{}', ?, ?)",
            [
                (
                    m.name,
                    m.cluster,
                    i,
                    json.dumps(m.distribution) if m.distribution else None,
                    m.corners,
                )
                for i, m in enumerate(members)
            ],
        )
        db.executemany(
            "INSERT INTO association VALUES (?, ?, ?, ?, ?, ?, ?, 'best', ?, ?)",
            [
                (a.cluster, a.formation, a.mean, *a.hdi, a.ratio, a.games, str(a.reason),
                 json.dumps(list(a.ranking)))
                for a in ASSOCIATIONS
            ],
        )  # fmt: skip
        if partition is not None:
            db.execute(
                "INSERT INTO meta VALUES ('partition', ?)", (json.dumps(partition.to_dict()),)
            )
        if threshold is not None:
            db.execute("INSERT INTO meta VALUES ('threshold', ?)", (str(threshold),))
    db.close()
    return path


def run_select(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", "select", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip


def test_select_reads_the_database_without_changing_it(tmp_path: Path) -> None:
    db = make_db(tmp_path / "farm.db")
    before = db.read_bytes()
    got = select(db, team="HighA")
    assert (got.cluster, got.formation, got.formation_path) == ("c2", "F1", "formations/F1")
    assert db.read_bytes() == before
    assert not (tmp_path / "farm.db-journal").exists()


def test_select_places_an_unknown_team_from_its_log(tmp_path: Path) -> None:
    db = make_db(tmp_path / "farm.db")
    log = write_log(tmp_path / "g.rcg.gz", [StagedCorner(NEAR_PACKED)] * 3, right="New")
    got = select(db, team="New", log=log)
    assert (got.cluster, got.formation, got.corners) == ("c1", "F2", 3)
    assert got.placed_by is Placement.NEAREST
    # without a name, the opponent is the one team of the log defending corners
    assert select(db, log=log).team == "New"


def test_select_uses_the_campaigns_partition(tmp_path: Path) -> None:
    halves = Partition((Block("box", 36.0, 52.5, -34.0, 34.0),), (0.0, 0.0))
    members = (
        Member("Deep", "c1", (11.0, 0.0), 5),
        Member("Up", "c2", (2.0, 9.0), 5),
    )
    db = make_db(tmp_path / "farm.db", members, halves, threshold=3.0)
    log = write_log(tmp_path / "g.rcg", [StagedCorner(HIGH)], right="New")
    got = select(db, team="New", log=log)
    assert got.cluster == "c1"  # 10 of 11 in the box by this two-block partition
    assert got.distance == pytest.approx(44.25 / 11)  # one player from rest into the box
    assert got.threshold == 3.0
    assert got.beyond_threshold


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"team": "Stranger"}, "unknown team 'Stranger'"),
        ({"team": "Ghost", "log": "g.rcg"}, "team 'Ghost' does not play in it"),
        ({"team": "Attack", "log": "g.rcg"}, "team 'Attack' defends no corner kick in it"),
        ({"log": "two.rcg"}, "cannot tell the opponent"),
    ],
)
def test_select_errors(tmp_path: Path, kwargs: dict, message: str) -> None:
    db = make_db(tmp_path / "farm.db")
    write_log(tmp_path / "g.rcg", [StagedCorner(PACKED)], right="New")
    write_log(tmp_path / "two.rcg", [StagedCorner(PACKED), StagedCorner(HIGH, "r")])
    if "log" in kwargs:
        kwargs["log"] = tmp_path / kwargs["log"]
    with pytest.raises(SelectionError, match=message):
        select(db, **kwargs)


def test_our_name_tells_the_opponent_apart(tmp_path: Path) -> None:
    db = make_db(tmp_path / "farm.db")
    log = write_log(tmp_path / "two.rcg", [StagedCorner(PACKED), StagedCorner(HIGH, "r")])
    assert select(db, log=log, us="Attack").team == "Defend"


def test_a_missing_or_foreign_database_is_a_store_error(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no such campaign database"):
        select(tmp_path / "none.db", team="X")
    sqlite3.connect(tmp_path / "other.db").execute("CREATE TABLE t(x)").connection.commit()
    with pytest.raises(StoreError, match="not a campaign database"):
        select(tmp_path / "other.db", team="X")


@pytest.mark.parametrize(
    ("args", "code", "stdout"),
    [
        (["--team", "PackB", "--print", "formation"], 0, "F2\n"),
        (["--team", "HighA", "--print", "formation-dir"], 0, "formations/F1\n"),
        (["--team", "PackA", "--print", "formation-dir"], 0, "formations/F2.conf\n"),
        (["--team", "Stranger", "--print", "formation-dir"], 5, ""),
        (["--team", "NoLog"], 5, ""),
    ],
)
def test_the_command_prints_what_a_start_script_needs(
    tmp_path: Path, args: list[str], code: int, stdout: str
) -> None:
    make_db(tmp_path / "farm.db")
    result = run_select("--db", "farm.db", *args, cwd=tmp_path)
    assert (result.returncode, result.stdout) == (code, stdout), result.stderr
    if code:
        assert result.stderr.startswith("cornerfarm: ")


def test_the_command_json_and_text(tmp_path: Path) -> None:
    make_db(tmp_path / "farm.db")
    write_log(tmp_path / "g.rcg", [StagedCorner(NEAR_PACKED)], right="New")
    result = run_select("--db", "farm.db", "--log", "g.rcg", "--print", "json", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    answer = json.loads(result.stdout)
    assert answer["team"] == "New"
    assert answer["placed_by"] == "nearest cluster by mean distance to members"
    assert answer["formation_spec"] == FORMATIONS["F2"]
    assert answer["hdi"] == [0.20, 0.24]
    text = run_select("--db", "farm.db", "--log", "g.rcg", cwd=tmp_path).stdout
    assert "nearest cluster by mean distance to members" in text
    assert "HDI [0.200, 0.240]" in text
    assert "ratio 1.73" in text


def test_the_command_wants_a_team_or_a_log(tmp_path: Path) -> None:
    make_db(tmp_path / "farm.db")
    result = run_select("--db", "farm.db", cwd=tmp_path)
    assert result.returncode == 2
    assert "--team NAME, --log GAME.rcg or --live HOST:PORT" in result.stderr


# --- a campaign clustered by positions --------------------------------------------------


def campaign_db(tmp_path: Path, logs: list[Path], played: dict[str, str]) -> Path:
    """A real campaign database whose clusters come from `logs` (clustered as `cornerfarm
    cluster` does), its association table filled as a finished campaign's would be:
    `played` team -> the formation of its cluster."""
    collection = collect(logs, PARTITION)
    clusters = cluster_teams(collection.teams, PARTITION, 3.0).clusters
    dump_clusters(clusters, tmp_path / "clusters.yaml")
    body = {
        "campaign": "pos",
        "formations": [{"name": "F1"}, {"name": "F2"}],
        "backend": {"name": "synthetic"},
        "clusters_from": "clusters.yaml",
        "store": {"path": "farm.db"},
        "opponents": [{"name": n, "true_rates": {"F1": 0.2, "F2": 0.1}} for n in played],
    }
    (tmp_path / "campaign.yaml").write_text(yaml.safe_dump(body))
    Store.create_or_resume(tmp_path / "farm.db", load_campaign(tmp_path / "campaign.yaml")).close()
    with sqlite3.connect(tmp_path / "farm.db") as db:
        for team, formation in played.items():
            db.execute(
                "INSERT OR REPLACE INTO association VALUES"
                " (?, ?, 0.3, 0.25, 0.35, NULL, 100, 'best', 'decided', '[]')",
                (clusters.cluster_of(team).name, formation),  # type: ignore[union-attr]
            )
    db.close()
    return tmp_path / "farm.db"


def positions_db(tmp_path: Path) -> Path:
    """`campaign_db` of staged logs: PackA's cluster plays F2, HighA's F1."""
    logs = tmp_path / "logs"
    logs.mkdir()
    write_log(logs / "1.rcg", [StagedCorner(PACKED)] * 2, right="PackA")
    write_log(logs / "2.rcg", [StagedCorner(HIGH)] * 3, right="HighA")
    return campaign_db(tmp_path, [logs], {"PackA": "F2", "HighA": "F1"})


def test_a_positions_campaign_places_a_new_team_by_its_defenders(tmp_path: Path) -> None:
    db = positions_db(tmp_path)
    data = read_db(db)
    assert data.distance is Distance.POSITIONS and data.support == 132
    log = write_log(tmp_path / "new.rcg", [StagedCorner(NEAR_PACKED)], right="Newcomer")
    got = select(db, log=log, us="Attack")
    assert (got.team, got.formation, got.placed_by) == ("Newcomer", "F2", Placement.NEAREST)
    assert got.distance == pytest.approx(np.hypot(0.5, 0.3), abs=1e-6)  # the whole shift


def test_the_bus_query_places_by_corners_and_refuses_a_distribution(tmp_path: Path) -> None:
    db = positions_db(tmp_path)
    seen = [[(x + 0.2, y) for x, y in HIGH]] * 2
    got = select_query(db, SelectQuery("Visitor", corners=[[list(p) for p in c] for c in seen]))
    assert (got.formation, got.corners) == ("F1", 2)
    assert got.distance == pytest.approx(0.2, abs=1e-6)
    assert select_query(db, SelectQuery("PackA")).formation == "F2"  # a known team by name
    with pytest.raises(SelectionError, match="send the positions of its corners"):
        select_query(db, SelectQuery("Visitor", distribution=list(counts(HIGH))))
