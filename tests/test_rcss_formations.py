"""helios-base formation files in each format, and home positions interpolated from them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from cornerfarm.common.errors import InvalidInputError
from cornerfarm.worker.rcss.formations import Formation, parse_formation, read_formation

# Three samples: the ball at (0, 0), (50, -30) and (50, 30); player u stands at
# (ball_x / 2 + u, ball_y / 2), so interpolation inside the triangle is exact.
BALLS = [(0.0, 0.0), (50.0, -30.0), (50.0, 30.0)]


def positions(ball: tuple[float, float]) -> list[tuple[float, float]]:
    return [(ball[0] / 2 + u, ball[1] / 2) for u in range(1, 12)]


def flat(points) -> list[float]:
    return [v for point in points for v in point]


def as_json() -> str:
    data = []
    for i, ball in enumerate(BALLS):
        entry = {"index": i, "ball": {"x": ball[0], "y": ball[1]}}
        entry.update({str(u): {"x": x, "y": y} for u, (x, y) in enumerate(positions(ball), 1)})
        data.append(entry)
    return json.dumps({"version": "", "method": "DelaunayTriangulation", "role": [], "data": data})


def as_v2(version: int) -> str:
    lines = [f"Formation DelaunayTriangulation {version}", "Begin Roles"]
    lines += [f"{u} Role{u} 0" for u in range(1, 12)] + ["End Roles"]
    lines.append(f"Begin Samples 2 {len(BALLS)}")
    for i, ball in enumerate(BALLS):
        lines += [f"----- {i} -----", f"Ball {ball[0]} {ball[1]}"]
        lines += [f"{u} {x} {y}" for u, (x, y) in enumerate(positions(ball), 1)]
    lines.append("End Samples")
    return "\n".join(lines)


def as_v1() -> str:
    lines = ["Formation DelaunayTriangulation", " ".join(f"Role{u} 0" for u in range(1, 12))]
    for ball in BALLS:
        lines.append(" ".join(str(v) for p in [ball, *positions(ball)] for v in p))
    return "\n".join([*lines, "End"])


def as_csv() -> str:
    lines = ["# made for a test", "Method,DelaunayTriangulation", "SampleData", "Size,3"]
    lines.append("idx,ballX,ballY," + ",".join(f"{u}X,{u}Y" for u in range(1, 12)))
    for i, ball in enumerate(BALLS):
        lines.append(f"{i}," + ",".join(str(v) for p in [ball, *positions(ball)] for v in p))
    return "\n".join(lines)


@pytest.mark.parametrize(
    "text",
    [as_json(), as_v2(2), as_v2(3), as_v1(), as_csv()],
    ids=["json", "v2", "v3", "v1", "csv"],
)
@pytest.mark.parametrize(
    ("ball", "expected"),
    [
        ((50.0, -30.0), positions((50.0, -30.0))),  # on a sample: that sample
        ((100 / 3, 0.0), positions((100 / 3, 0.0))),  # the centroid: linear inside
        ((40.0, 10.0), positions((40.0, 10.0))),
        ((-40.0, 0.0), positions((0.0, 0.0))),  # outside every triangle: nearest sample
        ((60.0, 33.0), positions((50.0, 30.0))),
    ],
)
def test_every_format_interpolates_the_same(text: str, ball, expected) -> None:
    home = parse_formation(text).home(ball)
    assert flat(home) == pytest.approx(flat(expected), abs=1e-9)


STATIC_TEXT = "Formation Static\n# kick-off\n" + "\n".join(
    f"{u} Role{u} {-u}.0 {u / 2}" for u in range(1, 12)
)
STATIC_CSV = "Method,Static\nRoleNumber,1,2,3,4,5,6,7,8,9,10,11\nPosition," + ",".join(
    f"{-u}.0,{u / 2}" for u in range(1, 12)
)


@pytest.mark.parametrize("text", [STATIC_TEXT, STATIC_CSV], ids=["text", "csv"])
def test_static_formations_ignore_the_ball(text: str) -> None:
    formation = parse_formation(text)
    assert formation.method == "Static"
    expected = [(-float(u), u / 2) for u in range(1, 12)]
    assert flat(formation.home((51.5, -33.0))) == pytest.approx(flat(expected))
    assert flat(formation.home((-20.0, 5.0))) == pytest.approx(flat(expected))


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "empty"),
        ("hello", "expected a JSON object"),
        ('{"method": "DelaunayTriangulation", "data": [{"ball": {"x": 0}}]}', "lacks"),
        ("{ not json", "bad JSON"),
        ("Formation Static\n1 Goalie -50 0", "lacks players"),
        ("Formation DelaunayTriangulation\nroles\n1 2 3", "24 numbers"),
        ("Formation DelaunayTriangulation 4\nsomething", "version 4"),
        ('{"method": "DelaunayTriangulation", "data": []}', "at least one sample"),
    ],
)
def test_bad_files_say_what_is_wrong(text: str, problem: str) -> None:
    with pytest.raises(InvalidInputError, match=problem):
        parse_formation(text)


def test_eleven_positions_per_sample() -> None:
    with pytest.raises(InvalidInputError, match="11 players"):
        Formation("Static", (((0.0, 0.0), ((1.0, 1.0),)),))


def test_read_formation_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "kickin-our-formation.conf"
    path.write_text("garbage")
    with pytest.raises(InvalidInputError, match=r"kickin-our-formation\.conf"):
        read_formation(path)
    with pytest.raises(InvalidInputError, match="cannot read"):
        read_formation(tmp_path / "absent.conf")


SHARED = Path(
    os.environ.get("CORNERFARM_HELIOS_FORMATIONS", Path(__file__).parents[2] / "shared" / "helios")
)


@pytest.mark.skipif(
    not (SHARED / "formations").is_dir(), reason=f"no helios formations at {SHARED}"
)
def test_real_corner_formation_puts_a_taker_at_the_corner() -> None:
    formation = read_formation(SHARED / "formations" / "F1" / "kickin-our-formation.conf")
    for y in (-33.0, 33.0):
        home = formation.home((51.5, y))
        nearest = min(((x - 51.5) ** 2 + (py - y) ** 2) ** 0.5 for x, py in home)
        assert nearest < 3.0
        assert home[0][0] < -45.0  # the goalie stays home
