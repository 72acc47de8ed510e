"""helios-base formation files (JSON and the older text formats) and their home positions.

A formation maps the ball's position to the 11 players' home positions. helios-base keeps
samples (ball -> 11 positions) and interpolates linearly inside the Delaunay triangle of
sample balls that holds the ball (outside all triangles: the nearest sample); a Static
formation has one set of positions. Formats read (as librcsc does): JSON (`{"method": ...,
"data": [...]}`), CSV (`Method,...`), text v1 (`Formation NAME [1]`, one line per sample),
v2/v3 (`Formation NAME 2|3` with `Begin Samples`), and `Formation Static`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay

from cornerfarm.common.errors import InvalidInputError

Point = tuple[float, float]


@dataclass(frozen=True)
class Formation:
    method: str
    """'DelaunayTriangulation' or 'Static'."""
    samples: tuple[tuple[Point, tuple[Point, ...]], ...]
    """(ball, 11 positions) per sample; a Static formation has one, with its ball at (0, 0)."""

    def __post_init__(self) -> None:
        if not self.samples:
            raise InvalidInputError("a formation needs at least one sample, got none")
        for i, (_ball, positions) in enumerate(self.samples):
            if len(positions) != 11:
                raise InvalidInputError(
                    f"formation sample {i} should place 11 players, places {len(positions)}"
                )

    @cached_property
    def _triangulation(self) -> Delaunay | None:
        if self.method == "Static" or len(self.samples) < 3:
            return None
        try:
            return Delaunay(np.array([b for b, _ in self.samples], dtype=float))
        except Exception:  # qhull refuses collinear samples: fall back to the nearest one
            return None

    def home(self, ball: Point) -> tuple[Point, ...]:
        """The 11 home positions (unum 1..11) for the ball at `ball`."""
        tri = self._triangulation
        table = np.array([p for _, p in self.samples], dtype=float)  # (samples, 11, 2)
        if tri is None:
            return _points(table[self._nearest(ball)])
        point = np.array(ball, dtype=float)
        simplex = int(tri.find_simplex(point))
        if simplex < 0:
            return _points(table[self._nearest(ball)])
        transform = tri.transform[simplex]
        b = transform[:2] @ (point - transform[2])
        weights = np.array([b[0], b[1], 1.0 - b[0] - b[1]])
        vertices = tri.simplices[simplex]
        return _points(np.tensordot(weights, table[vertices], axes=1))

    def _nearest(self, ball: Point) -> int:
        balls = np.array([b for b, _ in self.samples], dtype=float)
        return int(np.argmin(((balls - np.array(ball)) ** 2).sum(axis=1)))


def _points(array: np.ndarray) -> tuple[Point, ...]:
    return tuple((float(x), float(y)) for x, y in array)


def read_formation(path: Path) -> Formation:
    """The formation in the file at `path`, whichever format it is in."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InvalidInputError(f"cannot read formation file {path}: {exc.strerror}") from exc
    try:
        return parse_formation(text)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{path}: {exc}") from exc


def parse_formation(text: str) -> Formation:
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("#", "//"))]
    if not lines:
        raise InvalidInputError("empty formation file")
    first = lines[0]
    if first.startswith("{"):
        return _parse_json(text)
    if re.match(r"Method\s*,", first):
        return _parse_csv(lines)
    header = re.match(r"Formation\s+(\S+)(?:\s+(\d+))?", first)
    if header is None:
        raise InvalidInputError(
            f"expected a JSON object, 'Method,...' or 'Formation NAME [VERSION]', got {first!r}"
        )
    method, version = header.group(1), header.group(2)
    if method == "Static":
        return _parse_static_text(lines[1:])
    if len(lines) > 1 and lines[1] == "Begin Roles":
        return _parse_v2(method, lines[1:])
    if version not in (None, "1"):
        raise InvalidInputError(f"formation version {version} without a 'Begin Roles' section")
    return _parse_v1(method, lines[1:])


def _parse_json(text: str) -> Formation:
    try:
        body = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"bad JSON at line {exc.lineno}: {exc.msg}") from exc
    method = str(body.get("method", ""))
    samples = []
    try:
        for entry in body["data"]:
            ball = (float(entry["ball"]["x"]), float(entry["ball"]["y"]))
            positions = tuple(
                (float(entry[str(u)]["x"]), float(entry[str(u)]["y"])) for u in range(1, 12)
            )
            samples.append((ball, positions))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"JSON formation sample lacks or garbles {exc}") from exc
    if method == "Static":
        samples = [((0.0, 0.0), samples[0][1])] if samples else []
    return Formation(method, tuple(samples))


def _floats(fields: list[str], where: str) -> list[float]:
    try:
        return [float(f) for f in fields]
    except ValueError as exc:
        raise InvalidInputError(f"{where}: expected numbers, got {fields}") from exc


def _pairs(values: list[float]) -> tuple[Point, ...]:
    return tuple((values[i], values[i + 1]) for i in range(0, len(values) - 1, 2))


def _parse_csv(lines: list[str]) -> Formation:
    method = lines[0].split(",")[1].strip()
    samples = []
    for line in lines[1:]:
        fields = [f.strip() for f in line.split(",")]
        if method == "Static" and fields[0] == "Position":
            values = _floats(fields[1:23], "CSV Position")
            samples.append(((0.0, 0.0), _pairs(values)))
        elif fields[0].isdigit() and len(fields) >= 25:
            values = _floats(fields[1:25], f"CSV sample {fields[0]}")
            samples.append(((values[0], values[1]), _pairs(values[2:])))
    return Formation(method, tuple(samples))


def _parse_static_text(lines: list[str]) -> Formation:
    positions: dict[int, Point] = {}
    for line in lines:
        fields = line.split()
        if len(fields) >= 4 and fields[0].isdigit():
            x, y = _floats(fields[2:4], f"Static player {fields[0]}")
            positions[int(fields[0])] = (x, y)
    missing = sorted(set(range(1, 12)) - set(positions))
    if missing:
        raise InvalidInputError(f"Static formation lacks players {missing}")
    return Formation("Static", (((0.0, 0.0), tuple(positions[u] for u in range(1, 12))),))


def _parse_v1(method: str, lines: list[str]) -> Formation:
    samples = []
    for line in lines[1:]:  # lines[0] names the roles
        if line == "End":
            break
        values = _floats(line.split(), "v1 sample")
        if len(values) < 24:
            raise InvalidInputError(f"v1 sample should hold 24 numbers, holds {len(values)}")
        samples.append(((values[0], values[1]), _pairs(values[2:24])))
    return Formation(method, tuple(samples))


def _parse_v2(method: str, lines: list[str]) -> Formation:
    samples = []
    ball: Point | None = None
    players: dict[int, Point] = {}

    def close() -> None:
        if ball is not None:
            missing = sorted(set(range(1, 12)) - set(players))
            if missing:
                raise InvalidInputError(f"sample {len(samples)} lacks players {missing}")
            samples.append((ball, tuple(players[u] for u in range(1, 12))))

    in_samples = False
    for line in lines:
        if line.startswith("Begin Samples"):
            in_samples = True
        elif not in_samples:
            continue
        elif line.startswith("-----"):
            close()
            ball, players = None, {}
        elif line.startswith("Ball"):
            x, y = _floats(line.split()[1:3], "Ball line")
            ball = (x, y)
        elif line.startswith("End"):
            break
        else:
            fields = line.split()
            if len(fields) >= 3 and fields[0].isdigit():
                x, y = _floats(fields[1:3], f"player {fields[0]}")
                players[int(fields[0])] = (x, y)
    close()
    return Formation(method, tuple(samples))
