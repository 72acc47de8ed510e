"""Campaign files: the shipped example loads; every problem names file, line and key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cornerfarm.common.campaign.loader import example_path, load_campaign
from cornerfarm.common.errors import ConfigError
from cornerfarm.common.yamlsource import load_with_lines

from .farmkit import write_campaign


def test_paper_example_is_the_papers_setup() -> None:
    c = load_campaign(example_path("paper.yaml"))
    assert c.clusters == ("1", "2", "3")
    assert [f.name for f in c.formations] == ["F1", "F2", "F3"]
    assert len(c.opponents) == 14
    assert [len(c.opponents_of(k)) for k in c.clusters] == [3, 10, 1]
    assert c.decision.prior == (2.0, 2.0) and c.decision.rope == (-0.015, 0.015)
    # The cluster averages are the paper's Table 1 winners.
    for cluster, best in (("1", "F2"), ("2", "F3"), ("3", "F1")):
        teams = c.opponents_of(cluster)
        means = {
            f.name: sum(t.true_rates[f.name] for t in teams) / len(teams) for f in c.formations
        }
        assert max(means, key=means.get) == best


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


MINIMAL = """\
campaign: t
formations: [{name: F1}, {name: F2}]
opponents:
  - {name: A, cluster: c1, true_rates: {F1: 0.2, F2: 0.3}}
"""


def test_a_key_given_twice_is_a_problem_not_a_setting_lost(tmp_path: Path) -> None:
    text = MINIMAL + "decision:\n  rule: odds\n  mass: 0.9\n  rule: paper\n  delta: 2\n"
    with pytest.raises(ConfigError) as raised:
        load_campaign(write(tmp_path, text))
    problems = "\n".join(raised.value.problems)
    assert "c.yaml:8: key 'decision.rule': given twice (first on line 6); keep one" in problems
    assert "c.yaml:9: key 'decision.delta': delta must be strictly between 0 and 1" in problems


LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{n}: &{n} [{', '.join([f'*{p}'] * 10)}]\n" for p, n in zip("abcdefg", "bcdefgh", strict=True)
)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[a, b]: 1\n", r"c.yaml:5: a key must be a name, not a list"),
        ("? {a: 1}\n: 2\n", r"c.yaml:5: a key must be a name, not a mapping"),
        ("x: " + "1" * 5000 + "\n", r"c.yaml:5: key 'x': cannot read .*a number of 5,000 digits"),
        ("x: 2026-13-45\n", r"c.yaml:5: key 'x': cannot read the value '2026-13-45': month"),
        ("x: !!python/object:os.system ls\n", r"c.yaml:5: key 'x': cannot read this value"),
        ("x: &r [*r]\n", r"key 'x\[0\]': an alias refers to the value that holds it"),
        (LAUGHS, r"more than 100,000 values once its aliases are expanded"),
        ("x: " + "[" * 3000 + "]" * 3000 + "\n", r"c.yaml: values nested more deeply"),
        ("x: !!bool maybe\n", r"c.yaml:5: key 'x': cannot read the value 'maybe' as !!bool"),
        ("x: !!int ''\n", r"c.yaml:5: key 'x': cannot read the value '' as !!int"),
        ("x: !!timestamp nope\n", r"c.yaml:5: key 'x': .* as !!timestamp"),
        ("x: !mine {b: 1}\n", r"c.yaml:5: key 'x': a mapping tagged '!mine'; give it without"),
        ("x: !!set {b: null}\n", r"c.yaml:5: key 'x': a mapping tagged 'tag:yaml.org,2002:set'"),
        ("seed: 0x" + "f" * 4000 + "\n", r"c.yaml:5: key 'seed': .*: a number too long"),
        ("x: 1\ny: \x01\n", r"c.yaml:6: not valid YAML: character U\+0001 is not allowed"),
        ("d: {<<: {a: 1}, <<: {b: 2}}\n", r"c.yaml:5: key 'd': '<<' given twice"),
        ("1.5: x\n", r"c.yaml:5: key '1.5': unknown key"),
        ("decision: {prior: [1" + "0" * 400 + ", 2]}\n", r"'decision.prior': a number too large"),
        ("~: x\n", r"c.yaml:5: key 'None': unknown key"),
    ],
)
def test_yaml_that_python_cannot_hold_is_named_with_its_line(
    tmp_path: Path, text: str, expected: str
) -> None:
    with pytest.raises(ConfigError, match=expected):
        load_campaign(write(tmp_path, MINIMAL + text))


def test_a_file_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL)
    path.write_bytes(path.read_bytes() + b"x: \xff\n")
    with pytest.raises(ConfigError, match=r"c.yaml:5: not UTF-8 text"):
        load_campaign(path)


def test_a_key_given_twice_behind_an_alias_is_named_once(tmp_path: Path) -> None:
    text = MINIMAL + "x-base: &b {x: 1, x: 2}\nx-a: {<<: *b}\nx-c: *b\n"
    _, lines = load_with_lines(write(tmp_path, text), defer_twice=True)
    assert len(lines.twice) == 1 and "given twice (first on line 5)" in lines.twice[0]


def test_an_aliased_value_is_built_once(tmp_path: Path) -> None:
    """A large value aliased a thousand times costs its size once, not a thousand times."""
    blob = "eA==" * 25_000  # 100 kB of base64
    text = f"x-blob: &b !!binary {blob}\nx-copies: [{', '.join(['*b'] * 1000)}]\n"
    data, _ = load_with_lines(write(tmp_path, text))
    assert len({id(copy) for copy in data["x-copies"]}) == 1


def test_settings_of_the_wrong_type_are_named_each_on_its_key(tmp_path: Path) -> None:
    text = MINIMAL.replace("F1: 0.2", "F1: 1.4") + (
        "decision: {rule: od, block_games: 2.5, max_games: true, mass: abc, hdi_shortcut: 3}\n"
    )
    with pytest.raises(ConfigError) as raised:
        load_campaign(write(tmp_path, text))
    problems = raised.value.problems
    assert [p.split(": key ", 1)[1] for p in problems if "decision" in p] == [
        "'decision.rule': rule must be one of paper, glr, odds, got 'od'",
        "'decision.block_games': block_games must be a whole number, got 2.5",
        "'decision.max_games': max_games must be a whole number, got True",
        "'decision.mass': mass must be a number, got 'abc'",
        "'decision.hdi_shortcut': hdi_shortcut must be true or false, got 3",
    ]
    assert not any("missing the rate" in p for p in problems)  # F1 is given, out of range


def test_merge_keys_give_defaults_that_written_keys_override(tmp_path: Path) -> None:
    text = MINIMAL + "decision:\n  <<: {rule: odds, mass: 0.9, delta: 2}\n  mass: 0.8\n"
    with pytest.raises(ConfigError, match=r"c.yaml:6: key 'decision.delta'"):
        load_campaign(write(tmp_path, text))
    c = load_campaign(
        write(tmp_path, MINIMAL + "decision:\n  <<: {rule: odds, mass: 0.9}\n  mass: 0.8\n")
    )
    assert (c.decision.rule, c.decision.mass) == ("odds", 0.8)


def test_the_odds_rule_and_balanced_games_are_settings(tmp_path: Path) -> None:
    c = load_campaign(write(tmp_path, MINIMAL + "decision: {rule: odds, allocation: balanced}\n"))
    assert (c.decision.rule, c.decision.allocation) == ("odds", "balanced")
    assert not c.decision.allocation.by_round


def test_minimal_campaign_has_defaults(tmp_path: Path) -> None:
    c = load_campaign(write(tmp_path, MINIMAL))
    assert c.games.corner_kicks == 37 and c.games.success == ("goal",)
    assert c.bus.listen == ("tcp/127.0.0.1:7447",)
    assert c.store_path == tmp_path / "t.db"
    assert c.fingerprint


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (MINIMAL + "colour: red\n", "c.yaml:5: key 'colour': unknown key"),
        (MINIMAL + "decision: {rope: [0.1, -0.1]}\n", "c.yaml:5: key 'decision.rope'"),
        (MINIMAL + "decision: {rule: fancy}\n", "key 'decision.rule': rule must be one of"),
        (
            MINIMAL + "decision: {rule: odds, allocation: balance}\n",
            "allocation must be one of blocks, top-two, balanced, got 'balance'",
        ),
        (MINIMAL + "decision: {mass: 1.5}\n", "key 'decision.mass'"),
        (MINIMAL + "decision: {prior: [0, 2]}\n", "key 'decision.prior'"),
        (MINIMAL + "games: {corner_kicks: 0}\n", "key 'games.corner_kicks': must be 1 to 10000"),
        (MINIMAL + "games: {corner_kicks: 20000}\n", "must be 1 to 10000, got 20000"),
        (MINIMAL + "bus: {job_lease_s: 1000000000}\n", "key 'bus.job_lease_s': must be above 0"),
        (MINIMAL + "seed: 36893488147419103232\n", "key 'seed': must fit in 64 bits"),
        (MINIMAL.replace("{name: F2}", "{name: " + "F" * 129 + "}"), "a name has at most 128"),
        (MINIMAL.replace("campaign: t", "campaign: ''"), "jobs cannot travel on the bus"),
        (MINIMAL + "games: {success: ['']}\n", "at `$.success[0]`"),
        (MINIMAL + "bus: {mode: client}\n", "key 'bus.connect': mode client needs"),
        (MINIMAL + "bus: {listen: [localhost]}\n", "expected an endpoint like 'tcp/HOST:PORT'"),
        (MINIMAL.replace("F2: 0.3", "F3: 0.3"), "c.yaml:4: key 'opponents[0].true_rates.F3'"),
        (MINIMAL.replace("0.2", "1.2"), "a success rate must be a number in [0, 1]"),
        (MINIMAL.replace("cluster: c1, ", ""), "key 'opponents[0].cluster': opponent 'A' needs"),
        (MINIMAL.replace("{name: F2}", "{name: F1}"), "formation 'F1' is listed twice"),
        ("campaign: [unclosed\n", "c.yaml:2: not valid YAML"),
        ("", "the file is empty"),
    ],
)
def test_problems_name_file_line_and_key(tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_campaign(write(tmp_path, text))
    assert any(expected in p for p in info.value.problems), info.value.problems


def test_all_problems_reported_at_once(tmp_path: Path) -> None:
    text = MINIMAL + "colour: red\ngames: {corner_kicks: 0, retry_limit: 0}\n"
    with pytest.raises(ConfigError) as info:
        load_campaign(write(tmp_path, text))
    assert len(info.value.problems) == 3


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read"):
        load_campaign(tmp_path / "nope.yaml")


def clusters_file(tmp_path: Path) -> Path:
    from cornerfarm.common.opponents.partition import default_partition

    body = {
        "threshold": 3.0,
        "method": "complete",
        "partition": default_partition().to_dict(),
        "clusters": [
            {
                "name": "c1",
                "teams": [
                    {"name": "A", "corners": 10, "distribution": [1.0] * 11 + [0.0] * 8},
                    {"name": "Z", "corners": 4, "distribution": [0.0] * 8 + [1.0] * 11},
                ],
            },
        ],
    }
    import yaml

    path = tmp_path / "clusters.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def test_clusters_from_gives_clusters_and_keeps_other_teams(tmp_path: Path) -> None:
    clusters_file(tmp_path)
    text = MINIMAL.replace("cluster: c1, ", "") + "clusters_from: clusters.yaml\n"
    c = load_campaign(write(tmp_path, text))
    (a,) = c.opponents
    assert a.cluster == "c1" and a.corners == 10 and sum(a.distribution) == 11
    assert [m.name for m in c.members] == ["Z"]
    assert c.threshold == 3.0 and c.partition is not None


def test_clusters_from_disagreeing_cluster_is_a_problem(tmp_path: Path) -> None:
    clusters_file(tmp_path)
    text = MINIMAL.replace("cluster: c1", "cluster: c9") + "clusters_from: clusters.yaml\n"
    with pytest.raises(ConfigError, match="in cluster 'c9' here but in 'c1'"):
        load_campaign(write(tmp_path, text))


def test_per_team_settings(tmp_path: Path) -> None:
    assert load_campaign(write(tmp_path, MINIMAL + "per_team: true\n")).per_team_min_games == 10
    c = load_campaign(write(tmp_path, MINIMAL + "per_team: {min_games: 4}\n"))
    assert c.per_team and c.per_team_min_games == 4
    with pytest.raises(ConfigError, match=r"per_team\.min_games"):
        load_campaign(write(tmp_path, MINIMAL + "per_team: {min_games: 0}\n"))


def test_a_success_that_is_not_an_outcome_of_real_games_is_named(tmp_path: Path) -> None:
    """`success: [goals]` would count no corner as a success: it is a problem instead."""
    text = (
        example_path("helios.yaml")
        .read_text()
        .replace("success: [goal, shot_on_target]", "success: [goals, shot_on_target]")
    )
    with pytest.raises(ConfigError) as info:
        load_campaign(write(tmp_path, text))
    assert any(
        "key 'games.success[0]': 'goals' is not an outcome of backend rcss: one of box_possession,"
        in p
        for p in info.value.problems
    ), info.value.problems


def test_every_outcome_the_trainer_decides_is_declared_for_the_campaign() -> None:
    from cornerfarm.common.campaign import rcss_spec
    from cornerfarm.worker.rcss.outcomes import OUTCOMES

    assert rcss_spec.OUTCOMES == OUTCOMES


def test_the_odds_rule_counts_games_where_kicks_are_not_independent(tmp_path: Path) -> None:
    from cornerfarm.common.stats.policy import Unit

    def unit(**extra: object) -> Unit:
        return load_campaign(write_campaign(tmp_path, 7447, **extra)).decision.unit

    assert unit(decision={"rule": "odds"}) == Unit.KICK  # binomial synthetic games
    dispersed = {"backend_params": {"dispersion": 1.3}}
    assert unit(decision={"rule": "odds"}, **dispersed) == Unit.GAME
    assert unit(decision={"rule": "odds", "unit": "kick"}, **dispersed) == Unit.KICK
    assert unit(decision={"rule": "glr", "unit": "kick"}, **dispersed) == Unit.KICK
    with pytest.raises(ConfigError, match=r"key 'decision.rule': GLR counts corner kicks"):
        unit(decision={"rule": "glr"}, **dispersed)
    with pytest.raises(ConfigError, match=r"key 'decision.unit': unit game is the odds rule's"):
        unit(decision={"rule": "glr", "unit": "game"})
    with pytest.raises(ConfigError, match=r"dispersion: expected a number from 1"):
        unit(backend_params={"dispersion": 0.5})


def test_synthetic_games_with_a_dispersion_vary_that_much_more() -> None:
    from cornerfarm.common.stats.draws import game_successes

    rng = np.random.default_rng(3)
    for dispersion in (1.0, 1.3, 2.0):
        k = np.array([game_successes(rng, 37, 0.3, dispersion) for _ in range(20_000)])
        ratio = k.var() / (37 * 0.3 * 0.7)
        assert abs(k.mean() / 37 - 0.3) < 0.005 and abs(ratio - dispersion) < 0.06 * dispersion
