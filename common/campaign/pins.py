"""What a result must have been played with: the server, each team's programs and each
formation's files, pinned by what they are, not by where they are installed.

A game's provenance carries `pins`: item -> value, each item one thing that decides how
a game plays (`rcssserver` -> its version line, `programs/NAME` -> the SHA-256 of the
files a team's launch commands name, `formation/NAME` -> the SHA-256 of its formation
files). A campaign pins items itself (its `pins:` section), or the first result folded
that reports an item pins it in the database. A result whose item differs is refused,
naming the item and both values. Pure: the backends compute the values, the
coordinator's engine keeps the pins.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

SERVER = "rcssserver"
"""The server's version line, as `rcssserver --version` prints it ("rcssserver 19.0.0")."""
PROGRAMS = "programs"
"""`programs/NAME`: the SHA-256 over the contents of every file the launch commands of
formation or opponent NAME name (the player and coach programs, their config files)."""
FORMATION = "formation"
"""`formation/NAME`: the SHA-256 over the contents of NAME's formation files."""
SYNTHETIC = "synthetic"
"""The synthetic backend's game model (its version): what plays its games."""

SHA256 = re.compile(r"^[0-9a-f]{64}$")
MAX_VALUE = 200
"""A pinned value (a version line or a hash) is at most this long."""


def item(kind: str, name: str) -> str:
    return f"{kind}/{name}"


def value_problem(name: str, value: Any) -> str | None:
    """Why `value` cannot be the pin of item `name`, or None when it can."""
    if not isinstance(value, str) or not value.strip():
        return f"expected a non-empty text, got {value!r}"
    if len(value) > MAX_VALUE:
        return f"{len(value)} characters; a pin is at most {MAX_VALUE}"
    if name.split("/", 1)[0] in (PROGRAMS, FORMATION) and not SHA256.match(value):
        return f"expected a SHA-256 (64 hex digits, lower case), got {value!r}"
    return None


def reported(provenance: Mapping[str, Any]) -> dict[str, str] | str:
    """The pins a result's provenance reports, or why they cannot be read."""
    pins = provenance.get("pins", {})
    if not isinstance(pins, dict):
        return f"provenance 'pins' should be a map, got {type(pins).__name__}"
    out: dict[str, str] = {}
    for name, value in pins.items():
        problem = value_problem(str(name), value)
        if problem is not None:
            return f"provenance pin {name!r}: {problem}"
        out[str(name)] = value
    return out


@dataclass(frozen=True)
class Difference:
    """One pinned item a result was not played with."""

    item: str
    pinned: str
    got: str | None
    """None: the result does not say."""
    source: str
    """Where the pin comes from: 'the campaign', or the worker and job that set it."""

    @property
    def reason(self) -> str:
        got = "does not say" if self.got is None else f"was played with {self.got!r}"
        return f"{self.item}: {self.source} pins {self.pinned!r}, this game {got}"


def compare(
    pinned: Mapping[str, tuple[str, str]], got: Mapping[str, str], wanted: Iterable[str]
) -> tuple[list[Difference], dict[str, str]]:
    """The differences between what a result reports and the pins (item -> (value,
    source)) over the items it should report, and the items it reports that nothing
    pins yet (which it then pins)."""
    differences, new = [], {}
    for name in wanted:
        value = got.get(name)
        if name in pinned:
            expected, source = pinned[name]
            if value != expected:
                differences.append(Difference(name, expected, value, source))
        elif value is not None:
            new[name] = value
    return differences, new
