"""Every set play: situations in a campaign, their pairings, jobs, store, tables, the
Clusterer and the Selector per situation (synthetic games and written logs; real games
are tests/test_rcss_setplays.py)."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from cornerfarm.common.campaign.jobs import job_for, mismatch, probe_jobs
from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.errors import ConfigError, SelectionError
from cornerfarm.common.opponents.clustering import cluster_teams
from cornerfarm.common.opponents.clusters_file import (
    dump_clusters,
    load_all_clusters,
    load_clusters,
)
from cornerfarm.common.opponents.distance import Distance
from cornerfarm.common.opponents.distributions import collect
from cornerfarm.common.opponents.partition import default_partition
from cornerfarm.common.situations import (
    Situation,
    pairing_cluster,
    split_key,
    spot_problem,
)
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.strategy import strategy_table
from cornerfarm.coordinator.table import association_table, render
from cornerfarm.selector.data import select
from tests.rcgfixtures import StagedCorner, write_log

STRATEGY = """\
campaign: strat
seed: 7
situations:
  - corner_kick
  - {name: free_kick, spots: [[27.5, 0], [30, 14]]}
  - kick_in
formations:
  - {name: C1, situations: [corner_kick, kick_in]}
  - {name: C2, situations: [corner_kick, kick_in]}
  - {name: K1, situations: [free_kick]}
  - {name: K2, situations: [free_kick]}
backend: {name: synthetic, params: {duration_s: 0.0}}
games: {corner_kicks: 30, success: [goal]}
decision: {rule: odds, allocation: balanced, max_games: 300}
bus: {listen: ["tcp/127.0.0.1:PORT"]}
store: {path: strat.db}
opponents:
  - name: ZoneA
    cluster: zonal
    clusters: {free_kick: wall}
    true_rates:
      corner_kick: {C1: 0.30, C2: 0.08}
      free_kick: {K1: 0.05, K2: 0.25}
      kick_in: {C1: 0.08, C2: 0.30}
  - name: ManA
    cluster: man
    clusters: {free_kick: wall}
    true_rates:
      corner_kick: {C1: 0.08, C2: 0.30}
      free_kick: {K1: 0.05, K2: 0.25}
      kick_in: {C1: 0.30, C2: 0.08}
"""


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def problems_of(tmp_path: Path, text: str) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_campaign(write(tmp_path, text))
    return info.value.problems


# -- where a set play may be staged ---------------------------------------------------


@pytest.mark.parametrize(
    ("situation", "spot", "problem"),
    [
        (Situation.FREE_KICK, (27.5, 0.0), None),
        (Situation.FREE_KICK, (60.0, 0.0), "off the pitch"),
        (Situation.FREE_KICK, (-20.0, 0.0), "in our own half"),
        (Situation.FREE_KICK, (40.0, 5.0), "inside the penalty area"),
        (Situation.FREE_KICK, (40.0, 25.0), None),  # beside the area
        (Situation.INDIRECT_FREE_KICK, (40.0, 5.0), None),
        (Situation.INDIRECT_FREE_KICK, (50.0, 2.0), "inside the goal area"),
        (Situation.KICK_IN, (36.0, -34.0), None),
        (Situation.KICK_IN, (36.0, -30.0), "not on a touchline"),
        (Situation.CORNER_KICK, (51.5, -33.0), "give no spots"),
    ],
)
def test_a_spot_is_checked_against_the_rules_of_its_set_play(
    situation: Situation, spot: tuple[float, float], problem: str | None
) -> None:
    found = spot_problem(situation, spot)
    assert (found is None) if problem is None else (problem in (found or ""))


def test_keys_are_bare_for_corners_and_prefixed_otherwise() -> None:
    assert pairing_cluster(Situation.CORNER_KICK, "2") == "2"
    assert pairing_cluster(Situation.FREE_KICK, "wall") == "free_kick:wall"
    assert split_key("free_kick:wall") == (Situation.FREE_KICK, "wall")
    assert split_key("2") == (Situation.CORNER_KICK, "2")
    assert split_key("odd:name") == (Situation.CORNER_KICK, "odd:name")  # not a situation


# -- the campaign ---------------------------------------------------------------------


def test_a_strategy_campaign_has_one_cluster_per_situation_per_team(tmp_path: Path) -> None:
    campaign = load_campaign(write(tmp_path, STRATEGY.replace("PORT", "7400")))
    assert campaign.clusters == (
        "zonal", "man", "free_kick:wall", "kick_in:zonal", "kick_in:man",
    )  # fmt: skip
    assert [f.name for f in campaign.formations_of("free_kick:wall")] == ["K1", "K2"]
    assert [f.name for f in campaign.formations_of("kick_in:man")] == ["C1", "C2"]
    assert [o.name for o in campaign.opponents_of("free_kick:wall")] == ["ZoneA", "ManA"]
    assert campaign.situation_of("kick_in:man").success == ("goal", "box_possession")
    zone = campaign.opponent("ZoneA")
    assert zone.rates_in(Situation.FREE_KICK) == {"K1": 0.05, "K2": 0.25}
    job = job_for(campaign, "j1", 1, "free_kick:wall", "K2", "ZoneA", 5)
    assert (job.situation, job.spots, job.params["true_rate"]) == (
        Situation.FREE_KICK, [(27.5, 0.0), (30.0, 14.0)], 0.25,
    )  # fmt: skip
    assert job.success == ["goal"]
    # a worker started with the campaign file plays only what it says
    assert mismatch(campaign, job) is None
    moved = msgspec.structs.replace(job, spots=[(20.0, 0.0)])
    assert mismatch(campaign, moved) == "its field 'spots' differs from the campaign file's"
    wrong = msgspec.structs.replace(job, formation="C1")
    assert "does not play in 'free_kick:wall'" in (mismatch(campaign, wrong) or "")
    probes = probe_jobs(campaign)
    assert {(j.situation, j.formation) for j in probes} == {
        (Situation.CORNER_KICK, "C1"), (Situation.CORNER_KICK, "C2"),
        (Situation.FREE_KICK, "K1"), (Situation.FREE_KICK, "K2"),
        (Situation.KICK_IN, "C1"), (Situation.KICK_IN, "C2"),
    }  # fmt: skip


def test_corner_only_campaigns_keep_their_fingerprint(tmp_path: Path) -> None:
    paper = example_path("paper.yaml").read_text()
    plain = load_campaign(write(tmp_path, paper, "a.yaml"))
    said = load_campaign(write(tmp_path, "situations: [corner_kick]\n" + paper, "b.yaml"))
    more = paper.replace("formations:", "situations: [corner_kick, kick_in]\nformations:", 1)
    other = load_campaign(write(tmp_path, more, "c.yaml"))
    assert plain.fingerprint == said.fingerprint != other.fingerprint
    assert plain.corners_only and not other.corners_only
    assert plain.clusters == ("1", "2", "3")


def test_every_bad_set_play_is_named_before_any_game(tmp_path: Path) -> None:
    text = (
        STRATEGY.replace("PORT", "7400")
        .replace("  - kick_in\n", "  - penalty\n  - {name: kick_in, spots: [[30, 20]]}\n")
        .replace("[[27.5, 0], [30, 14]]", "[[40, 0], [-10, 5], [70, 0]]")
        .replace("{name: K1, situations: [free_kick]}", "{name: K1, situations: [goal_kick]}")
        .replace("cluster: man\n", "cluster: 'a:b'\n")
    )
    problems = "\n".join(problems_of(tmp_path, text))
    for expected in (
        "no situation 'penalty'",
        "situations[1].spots[0]': free_kick: (40, 0) is inside the penalty area",
        "situations[1].spots[1]': free_kick: (-10, 5) is in our own half",
        "situations[1].spots[2]': free_kick: (70, 0) is off the pitch",
        "situations[3].spots[0]': kick_in: (30, 20) is not on a touchline",
        "'goal_kick' is not a situation of this campaign",
        "a cluster's name may not hold ':', got 'a:b'",
    ):
        assert expected in problems, problems


def test_rates_per_situation_must_cover_each_and_only_its_formations(tmp_path: Path) -> None:
    text = STRATEGY.replace("PORT", "7400").replace(
        "      free_kick: {K1: 0.05, K2: 0.25}\n      kick_in: {C1: 0.08, C2: 0.30}\n",
        "      free_kick: {K1: 0.05, C1: 0.25}\n",
    )
    problems = "\n".join(problems_of(tmp_path, text))
    assert "missing the rates in situation kick_in" in problems
    assert "true_rates.free_kick.C1': no formation named 'C1' here; formations: K1, K2" in (
        problems
    )
    assert "true_rates.free_kick': missing the rate of formation 'K2'" in problems


def test_a_formation_file_must_stand_for_the_role_its_situation_reads(tmp_path: Path) -> None:
    text = example_path("setplays.yaml").read_text()
    wrong = text.replace("     formation_role: setplay-our-formation.conf,\n", "", 1)
    problems = "\n".join(problems_of(tmp_path, wrong))
    assert (
        "Crowd: free_kick reads setplay-our-formation.conf, but its formation_file stands "
        "for kickin-our-formation.conf" in problems
    ), problems
    indirect = text.replace("  - corner_kick\n", "  - corner_kick\n  - indirect_free_kick\n", 1)
    problems = "\n".join(problems_of(tmp_path, indirect))
    assert "no formation plays situation indirect_free_kick" in problems
    assert "Zonal: indirect_free_kick reads indirect-freekick-opp-formation.conf" in problems, (
        problems
    )


def test_the_shipped_set_play_campaigns_load() -> None:
    corners = load_campaign(example_path("helios.yaml"))
    assert corners.corners_only and corners.clusters == ("zonal", "man-marking", "high-line")
    setplays = load_campaign(example_path("setplays.yaml"))
    assert [s.situation for s in setplays.situations] == [
        Situation.CORNER_KICK, Situation.FREE_KICK, Situation.KICK_IN,
    ]  # fmt: skip
    assert len(setplays.clusters) == 9
    files = {f.spec["formation_file"] for f in setplays.formations}
    files |= {o.spec["formation_file"] for o in setplays.opponents}
    shipped = Path(str(example_path("helios.yaml"))).parent / "formations"
    for name in files:
        assert (shipped / name.split("}/", 1)[1]).is_file(), name


# -- the farm, the store and the tables ----------------------------------------------


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cornerfarm.cli.main", *args],
        cwd=cwd, capture_output=True, text=True, timeout=240, check=False,
    )  # fmt: skip


@pytest.fixture(scope="module")
def strategy_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A strategy campaign played to its end by a real farm on loopback (demo)."""
    tmp = tmp_path_factory.mktemp("strategy")
    from tests.farmkit import free_port

    write(tmp, STRATEGY.replace("PORT", str(free_port())), "strat.yaml")
    done = run(["demo", "--campaign", "strat.yaml", "--db", "strat.db", "--quiet"], tmp)
    assert done.returncode == 0, done.stderr
    assert "situation    cluster" in done.stdout  # the table says which set play
    return tmp / "strat.db"


def test_a_farm_finds_each_situations_best_formation(strategy_db: Path) -> None:
    store = Store.read_only(strategy_db)
    try:
        table = association_table(store)
        rows = {(r["situation"], r["cluster"]): r["formation"] for r in table["rows"]}
        assert rows == {
            ("corner_kick", "zonal"): "C1",
            ("corner_kick", "man"): "C2",
            ("free_kick", "wall"): "K2",
            ("kick_in", "zonal"): "C2",
            ("kick_in", "man"): "C1",
        }
        assert all(r["status"] == "finished" for r in table["rows"])
        assert render(table, "csv").splitlines()[0].startswith("situation,cluster,formation")
        # each pairing played only the formations of its situation
        games = store.conn.execute("SELECT DISTINCT cluster, formation FROM ledger").fetchall()
        assert {f for c, f in games if c == "free_kick:wall"} <= {"K1", "K2"}
        assert not {f for c, f in games if c != "free_kick:wall"} & {"K1", "K2"}
        strategy = strategy_table(store, team="ZoneA")["rows"]
    finally:
        store.close()
    assert [(r["situation"], r["formation"]) for r in strategy] == [
        ("corner_kick", "C1"), ("free_kick", "K2"), ("kick_in", "C2"),
    ]  # fmt: skip
    assert all(r["team_games"] > 0 and r["games"] > 0 for r in strategy)


def test_table_strategy_and_select_per_situation(strategy_db: Path) -> None:
    cwd = strategy_db.parent
    done = run(["table", "--db", "strat.db", "--strategy", "--format", "csv"], cwd)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "team,situation,cluster,formation,mean,hdi_lo,hdi_hi,games,team_games,status"
    assert len(lines) == 1 + 2 * 3  # two teams, three set plays each
    nobody = run(["table", "--db", "strat.db", "--strategy", "--team", "Nobody"], cwd)
    assert nobody.returncode == 5 and "no team 'Nobody' is played" in nobody.stderr
    both = run(["table", "--db", "strat.db", "--strategy", "--per-team"], cwd)
    assert both.returncode == 2 and "not both" in both.stderr
    whole = run(["select", "--db", "strat.db", "--team", "ManA", "--print", "formation"], cwd)
    assert whole.stdout.splitlines() == ["corner_kick C2", "free_kick K2", "kick_in C1"]
    one = run(
        ["select", "--db", "strat.db", "--team", "ManA", "--situation", "kick_in",
         "--print", "json"], cwd,
    )  # fmt: skip
    answer = json.loads(one.stdout)
    assert (answer["situation"], answer["cluster"], answer["formation"]) == (
        "kick_in", "kick_in:man", "C1",
    )  # fmt: skip
    absent = run(["select", "--db", "strat.db", "--team", "ManA", "--situation",
                  "indirect_free_kick"], cwd)  # fmt: skip
    assert absent.returncode != 0 and "studies no indirect_free_kick" in absent.stderr
    assert "Traceback" not in absent.stderr


def test_a_corner_database_of_schema_5_is_upgraded_to_pairings(tmp_path: Path) -> None:
    campaign = load_campaign(example_path("paper.yaml"))
    path = tmp_path / "old.db"
    Store.create_or_resume(path, campaign).close()
    with sqlite3.connect(path) as db:  # as schema 5 left it
        db.execute("DROP TABLE pairings")
        db.execute("DROP TABLE situation_members")
        db.execute("UPDATE meta SET value = '5' WHERE key = 'schema'")
    reader = Store.read_only(path)  # reads it as it is, upgraded or not
    try:
        assert reader.teams.clusters() == ["1", "2", "3"]
    finally:
        reader.close()
    store = Store.create_or_resume(path, campaign)
    try:
        assert store.meta("schema") == "6"
        assert len(store.teams.opponents()) == len(campaign.opponents)
        assert store.teams.situations() == [Situation.CORNER_KICK]
    finally:
        store.close()


# -- the Clusterer and the Selector per situation -------------------------------------

WALL = ((9.2, -1.0), (9.2, 0.0), (9.2, 1.0), (15.0, -5.0), (15.0, 5.0), (18.0, 0.0))
"""A free-kick defence relative to the ball: a wall of three and three behind it."""
SPREAD = ((9.2, -6.0), (12.0, 6.0), (20.0, -12.0), (20.0, 12.0), (22.0, 0.0), (24.0, 3.0))


def at(ball: tuple[float, float], offsets: tuple[tuple[float, float], ...], keeper: bool = True):
    """Defenders placed relative to the ball, a keeper on the goal line first."""
    placed = [(ball[0] + dx, ball[1] + dy) for dx, dy in offsets]
    return [(52.0, 0.0), *placed] if keeper else placed


def free_kicks(ball: tuple[float, float], offsets, n: int = 3) -> list[StagedCorner]:
    defence = at(ball, offsets)
    return [StagedCorner(defence, mode="free_kick", ball=ball)] * n


def test_a_defence_that_shifts_with_the_ball_is_one_defence(tmp_path: Path) -> None:
    """Two teams with the same wall at different spots are one cluster at free kicks; a
    team that spreads out is another; free kicks in the kicking team's own half and
    corners are not free kicks."""
    central, wide = (27.5, 0.0), (31.0, -13.0)
    logs = [
        write_log(tmp_path / "a.rcg", free_kicks(central, WALL), right="WallNear"),
        write_log(tmp_path / "b.rcg", free_kicks(wide, WALL), right="WallWide"),
        write_log(tmp_path / "c.rcg", free_kicks(central, SPREAD), right="Spread"),
        write_log(tmp_path / "d.rcg", free_kicks((-20.0, 5.0), SPREAD), right="OwnHalf"),
    ]
    partition = default_partition()
    found = collect(logs, partition, situation=Situation.FREE_KICK)
    assert sorted(t.name for t in found.teams) == ["Spread", "WallNear", "WallWide"]
    assert [u.name for u in found.unplaced if u.name == "OwnHalf"] == ["OwnHalf"]
    # the wall is ball-relative: +x towards goal from the ball
    clustering = cluster_teams(found.teams, partition, 1.0, distance=Distance.POSITIONS)
    groups = sorted(sorted(c.team_names) for c in clustering.clusters.clusters)
    assert groups == [["Spread"], ["WallNear", "WallWide"]]
    corners = collect(logs, partition)
    assert not corners.teams  # no corner kick in these logs


def test_one_clusters_file_holds_one_clustering_per_situation(tmp_path: Path) -> None:
    logs = [
        write_log(
            tmp_path / "a.rcg",
            [*free_kicks((27.5, 0.0), WALL), StagedCorner([(50.0, -2.0), (45.0, -5.0)])],
            right="A",
        ),
        write_log(tmp_path / "b.rcg", free_kicks((27.5, 0.0), SPREAD), right="B"),
    ]
    out = tmp_path / "clusters.yaml"
    done = run(
        ["cluster", *map(str, logs), "--situation", "free_kick", "--situation", "corner_kick",
         "--threshold", "1", "--out", str(out)], tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "== free_kick" in done.stdout and (tmp_path / "distances-free_kick.csv").is_file()
    found = load_all_clusters(out)
    assert set(found) == {Situation.FREE_KICK, Situation.CORNER_KICK}
    assert len(found[Situation.FREE_KICK].clusters) == 2
    with pytest.raises(ConfigError, match="no clustering of kick_in in it"):
        load_clusters(out, Situation.KICK_IN)
    blocks = run(
        ["cluster", str(logs[0]), "--situation", "free_kick", "--distance", "blocks",
         "--out", str(tmp_path / "x.yaml")], tmp_path,
    )  # fmt: skip
    assert blocks.returncode == 2 and "--distance positions" in blocks.stderr


def test_a_campaign_takes_each_situations_clusters_from_the_file(tmp_path: Path) -> None:
    found = {}
    for situation, groups in (
        (Situation.CORNER_KICK, {"deep": ["ZoneA", "ManA", "Other"]}),
        (Situation.FREE_KICK, {"wall": ["ZoneA", "Other"], "spread": ["ManA"]}),
    ):
        logs = []
        for name in (n for names in groups.values() for n in names):
            cluster = next(c for c, names in groups.items() if name in names)
            offsets = WALL if cluster in ("wall", "deep") else SPREAD
            kicks = (
                free_kicks((27.5, 0.0), offsets)
                if situation == Situation.FREE_KICK
                else [StagedCorner(at((30.0, -20.0), offsets))] * 2
            )
            logs.append(write_log(tmp_path / f"{situation}-{name}.rcg", kicks, right=name))
        teams = collect(logs, default_partition(), situation=situation).teams
        made = cluster_teams(teams, default_partition(), 1.0, distance=Distance.POSITIONS)
        found[situation] = made.clusters
    dump_clusters(found, tmp_path / "clusters.yaml")
    text = (
        STRATEGY.replace("PORT", "7400")
        .replace("  - kick_in\n", "")
        .replace("[corner_kick, kick_in]", "[corner_kick]")
        .replace("    cluster: zonal\n    clusters: {free_kick: wall}\n", "")
        .replace("    cluster: man\n    clusters: {free_kick: wall}\n", "")
        .replace("      kick_in: {C1: 0.08, C2: 0.30}\n", "")
        .replace("      kick_in: {C1: 0.30, C2: 0.08}\n", "")
        .replace("store:", "clusters_from: clusters.yaml\nstore:")
    )
    campaign = load_campaign(write(tmp_path, text))
    wall = next(c.name for c in found[Situation.FREE_KICK].clusters if "ZoneA" in c.team_names)
    spread = next(c.name for c in found[Situation.FREE_KICK].clusters if "ManA" in c.team_names)
    assert campaign.opponent("ZoneA").cluster_in(Situation.FREE_KICK) == wall
    assert campaign.opponent("ManA").cluster_in(Situation.FREE_KICK) == spread
    assert {o.name for o in campaign.situation_members[Situation.FREE_KICK]} == {
        "ZoneA", "ManA", "Other",
    }  # fmt: skip
    # the Selector places an unknown team by its free-kick defence
    db = tmp_path / "strat.db"
    Store.create_or_resume(db, campaign).close()
    log = write_log(tmp_path / "new.rcg", free_kicks((30.0, 10.0), SPREAD), right="New")
    placed = pairing_cluster(Situation.FREE_KICK, spread)
    with pytest.raises(SelectionError, match=f"team 'New' is in cluster '{placed}', which has "
                       "no associated formation yet"):  # fmt: skip
        select(db, team="New", log=log, situation=Situation.FREE_KICK)  # no game played yet
    with pytest.raises(SelectionError, match="defends no free kick in it"):
        select(db, team="Attack", log=log, situation=Situation.FREE_KICK)
    # a campaign that asks for a set play the file does not hold is refused
    more = text.replace("situations:\n", "situations:\n  - kick_in\n", 1)
    more = more.replace("formations:\n", "formations:\n  - {name: C3, situations: [kick_in]}\n")
    problems = "\n".join(problems_of(tmp_path, more))
    assert "holds no clustering of kick_in" in problems, problems


# -- staging and judging other set plays (pure: no server) ----------------------------


def test_a_set_play_is_staged_at_its_spots_in_turn_with_its_play_mode() -> None:
    from cornerfarm.worker.rcss.outcomes import Rules
    from cornerfarm.worker.rcss.trainer import CornerPlan, set_play_ball, stage_commands

    rules = Rules(attackers="A", side="r", staged_mode="free_kick")
    plan = CornerPlan(corners=4, rules=rules, spots=((27.5, 0.0), (31.0, -13.0)))
    # the right side attacks x = -52.5: the spot is turned with it
    assert [set_play_ball(plan, i) for i in range(3)] == [
        (-27.5, -0.0),
        (-31.0, 13.0),
        (-27.5, -0.0),
    ]
    commands = stage_commands(plan, set_play_ball(plan, 1))
    assert commands[0] == "(recover)" and commands[-1] == "(change_mode free_kick_r)"
    corners = CornerPlan(corners=2, rules=Rules(attackers="A"))
    assert set_play_ball(corners, 0) == (51.5, -33.0)  # no spots: the referee's corner


def test_a_kick_in_can_end_with_an_attacker_holding_the_ball_in_the_box() -> None:
    from cornerfarm.worker.rcss.outcomes import RESTAGE, CornerWatch, Cycle, Rules
    from cornerfarm.worker.rcss.protocol import Ball, Player

    def p(team: str, unum: int, x: float, y: float) -> Player:
        return Player(team, unum, unum == 1, x, y, 0.0, 0.0, 0.0, 0.0)

    rules = Rules(attackers="A", staged_mode="kick_in", box_control=True)
    start = Ball(36.0, -34.0, 0.0, 0.0)
    in_box = Ball(44.0, -10.0, 0.2, 0.0)

    def judged(cycles: list[Cycle], rules: Rules = rules) -> tuple[str, str] | None:
        watch = CornerWatch(rules, staged_step=0)
        for cycle in cycles:
            verdict = watch.feed(cycle)
            if verdict is not None:
                return verdict.outcome, verdict.reason
        return None

    staged = [Cycle(1, start, (), ("kick_in_l",)), Cycle(2, start, (), ("play_on",))]
    held = [Cycle(3 + i, in_box, (p("A", 9, 44.3, -10.2), p("D", 2, 30.0, 0.0))) for i in range(3)]
    assert judged(staged + held) == ("box_possession", "attacker holds it in the box")
    # one cycle near it is a touch, not control
    assert judged(staged + held[:1] + [Cycle(5, in_box)] * 2) is None
    # a defender's touch first: captured, whatever the attacker does later
    touched = [Cycle(3 + i, in_box, (p("D", 2, 44.2, -10.1),)) for i in range(2)]
    later = [Cycle(5 + i, in_box, held[0].players) for i in range(12)]
    assert judged(staged + touched + later) == ("captured", "defender touch")
    # outside the box it is no possession; without box_control it is not judged
    outside = Ball(30.0, -25.0, 0.0, 0.0)
    wide = [Cycle(3 + i, outside, (p("A", 9, 30.2, -25.0),)) for i in range(3)]
    assert judged(staged + wide) is None
    plain = Rules(attackers="A", staged_mode="kick_in")
    assert judged(staged + held, plain) is None
    # the staged mode is the set play's: a corner's mode before the kick restages it
    wrong = [Cycle(1, start, (), ("kick_in_l", "corner_kick_l"))]
    assert judged(wrong) == (RESTAGE, "corner_kick_l before the kick")


def test_the_terminal_dashboard_groups_clusters_by_set_play() -> None:
    from rich.console import Console

    from cornerfarm.cli.dashboard import render as dashboard

    def cluster(key: str) -> dict:
        row = {"formation": "K1", "status": "active", "games": 3, "n": 60, "k": 9,
               "mean": 0.15, "hdi": [0.1, 0.2]}  # fmt: skip
        return {"cluster": key, "formations": [row], "decided": [], "association": None}

    keys = ("kick_in:man", "free_kick:wall", "zonal", "kick_in:alpha", "man")
    console = Console(width=100, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(dashboard(None, {k: cluster(k) for k in keys}, {}))
    lines = [line.strip() for line in console.export_text().splitlines()]
    headers = [line for line in lines if line in ("corner kicks", "free kicks", "kick-ins")]
    assert headers == ["corner kicks", "free kicks", "kick-ins"]
    titles = [line for line in lines if "cluster " in line]
    assert [t.split("cluster ")[1].split()[0] for t in titles] == [
        "man", "zonal", "wall", "alpha", "man",
    ]  # fmt: skip


def test_the_bus_query_and_the_live_selector_answer_per_set_play(strategy_db: Path) -> None:
    from cornerfarm.common.messages import SelectQuery
    from cornerfarm.common.opponents.distributions import DefendedCorner
    from cornerfarm.selector.data import read_db, select_query
    from cornerfarm.selector.live import LivePlacer

    asked = SelectQuery("ZoneA", situation=Situation.KICK_IN)
    assert select_query(strategy_db, asked).formation == "C2"
    assert select_query(strategy_db, SelectQuery("ZoneA")).formation == "C1"  # corners
    data = {s: read_db(strategy_db, s) for s in (Situation.CORNER_KICK, Situation.FREE_KICK)}
    placer = LivePlacer(data, us="Attack")
    seen = ((10.0, 0.0), (12.0, 3.0))

    def defended(situation: Situation, time: int) -> DefendedCorner:
        return DefendedCorner("live", time, "ManA", "Attack", seen, (2, 3), situation)

    corner = placer.corner(defended(Situation.CORNER_KICK, 100), 0.0)
    free = placer.corner(defended(Situation.FREE_KICK, 200), 0.0)
    assert corner is not None and free is not None
    assert (corner.selection.formation, free.selection.formation) == ("C2", "K2")
    assert "defended free kick 1" in free.describe()
    assert placer.corner(defended(Situation.KICK_IN, 300), 0.0) is None  # not watched


def test_a_query_or_a_job_naming_no_set_play_is_refused() -> None:
    from cornerfarm.common import messages as m
    from cornerfarm.common.errors import DecodeError

    assert m.decode_select(b'{"team": "X", "situation": "free_kick"}').situation == "free_kick"
    with pytest.raises(DecodeError, match="situation"):
        m.decode_select(b'{"team": "X", "situation": "penalty"}')
    campaign = load_campaign(example_path("setplays.yaml"))
    job = job_for(campaign, "j1", 1, "kick_in:zonal", "Near", "Zonal", 1)
    wire = m.to_dict(job)
    assert m.decode(msgspec.msgpack.encode(wire), m.Job) == job
    for bad in ({"situation": "penalty"}, {"spots": [[80.0, 0.0]]}, {"spots": [[1.0, 0.0]] * 17}):
        with pytest.raises(DecodeError):
            m.decode(msgspec.msgpack.encode({**wire, **bad}), m.Job)
