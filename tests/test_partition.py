"""The block partition: which block a point is in, the ground distance, the YAML form."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import yaml

from cornerfarm.common.errors import ConfigError
from cornerfarm.common.opponents.partition import Block, Partition, default_partition

DEFAULT = default_partition()


def test_the_default_has_the_papers_19_blocks_tiling_the_attacking_third() -> None:
    assert DEFAULT.size == 19
    assert DEFAULT.names[-1] == "rest"
    area = sum((b.x1 - b.x0) * (b.y1 - b.y0) for b in DEFAULT.blocks)
    assert area == pytest.approx(35.0 * 68.0)
    assert not any(a.overlaps(b) for a, b in itertools.combinations(DEFAULT.blocks, 2))


@pytest.mark.parametrize(
    ("point", "block"),
    [
        ((50.0, -5.0), "C3"),  # in front of goal, the corner's side
        ((50.0, 5.0), "C4"),
        ((40.0, -15.0), "B2"),
        ((30.0, 30.0), "A6"),
        ((40.0, 0.0), "B3"),  # on the shared edge y = 0: the block listed first
        ((36.0, -5.0), "A3"),  # on the shared edge x = 36
        ((17.5, 0.0), "A3"),  # on the attacking-third line: inside
        ((17.49, 0.0), "rest"),
        ((-30.0, 10.0), "rest"),
        ((53.2, -5.0), "C3"),  # just behind the goal line: clamped onto it
        ((60.0, -40.0), "C1"),  # far outside the corner: clamped into it
    ],
)
def test_block_of_a_point(point: tuple[float, float], block: str) -> None:
    assert DEFAULT.names[int(DEFAULT.block_of([point])[0])] == block


def test_counts_is_a_histogram_of_the_points() -> None:
    points = [(50.0, -5.0), (50.0, -4.0), (0.0, 0.0), (30.0, 30.0)]
    counts = DEFAULT.counts(points)
    assert counts.sum() == 4
    assert counts[DEFAULT.names.index("C3")] == 2
    assert counts[-1] == 1


def test_ground_distance_is_a_metric_between_centres() -> None:
    d = DEFAULT.ground_distance()
    assert d.shape == (19, 19)
    assert np.array_equal(d, d.T)
    assert np.all(np.diag(d) == 0)
    assert np.all(d[:, :, None] <= d[:, None, :].transpose(0, 2, 1) + d[None, :, :] + 1e-9)
    c3, rest = DEFAULT.names.index("C3"), DEFAULT.names.index("rest")
    assert d[c3, rest] == pytest.approx(np.hypot(49.75 - 8.75, -4.58))


def test_yaml_round_trip() -> None:
    custom = Partition(
        (Block("near", 36.0, 52.5, -34.0, 0.0), Block("far", 36.0, 52.5, 0.0, 34.0)), (0.0, 0.0)
    )
    for partition in (DEFAULT, custom):
        text = yaml.safe_dump(partition.to_dict())
        assert Partition.from_dict(yaml.safe_load(text)) == partition


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["blocks"][1].update(x=[20.0, 40.0]), "'A2' and 'B2' overlap"),
        (lambda d: d["blocks"][0].update(x=[36.0, 17.5]), "blocks[0]: expected x0 < x1"),
        (lambda d: d["blocks"][0].update(y=[0, "a"]), "blocks[0].y: expected two finite"),
        (lambda d: d["blocks"][2].update(name="A1"), "'A1' is used twice"),
        (lambda d: d["blocks"][2].update(name="rest"), "'rest' is used twice or is reserved"),
        (lambda d: d["blocks"][0].update(colour="red"), "blocks[0]: expected {name"),
        (lambda d: d.update(blocks=[]), "blocks: expected a non-empty list"),
        (lambda d: d["rest"].update(centre=[1.0]), "rest.centre: expected two finite"),
        (lambda d: d.update(grid=3), "unknown key(s) ['grid']"),
    ],
)
def test_bad_partitions_name_the_key(mutate, message: str) -> None:
    data = DEFAULT.to_dict()
    mutate(data)
    with pytest.raises(ConfigError) as info:
        Partition.from_dict(data, "camp.yaml: partition")
    assert any(message in p and p.startswith("camp.yaml: partition") for p in info.value.problems)
