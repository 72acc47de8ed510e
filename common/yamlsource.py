"""YAML read with line numbers, so that every configuration problem can name its line.

`load_with_lines` returns plain Python values plus a map from key path (a tuple of
keys and list indices) to the 1-based line it came from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cornerfarm.common.errors import ConfigError

KeyPath = tuple[str | int, ...]


class LineMap:
    """Where each key path of a YAML document was written."""

    def __init__(self, path: Path, lines: dict[KeyPath, int]) -> None:
        self.path = path
        self._lines = lines

    def where(self, key: KeyPath) -> str:
        """`FILE:LINE: key 'a.b[0].c'`, using the nearest enclosing key that has a line."""
        probe = tuple(key)
        while probe and probe not in self._lines:
            probe = probe[:-1]
        line = self._lines.get(probe)
        location = f"{self.path}:{line}" if line else str(self.path)
        return f"{location}: key {dotted(key)!r}" if key else location


def dotted(key: KeyPath) -> str:
    out = ""
    for part in key:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def load_with_lines(path: Path) -> tuple[Any, LineMap]:
    """Parse `path`; ConfigError names the file and line of a syntax error."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the file: {exc.strerror or exc}") from exc
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{path}{line}: not valid YAML: {problem}") from exc
    lines: dict[KeyPath, int] = {}
    if node is None:
        return None, LineMap(path, lines)
    return _convert(node, (), lines, path), LineMap(path, lines)


def _convert(node: yaml.Node, key: KeyPath, lines: dict[KeyPath, int], path: Path) -> Any:
    lines.setdefault(key, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            name = yaml.SafeLoader(  # scalars only: keys are plain names
                ""
            ).construct_object(key_node)
            line = key_node.start_mark.line + 1
            if name in out:  # YAML would keep the last silently: a setting lost
                raise ConfigError(
                    f"{path}:{line}: key {dotted((*key, name))!r}: given twice (first on line "
                    f"{lines[(*key, name)]}); keep one"
                )
            lines[(*key, name)] = line
            out[name] = _convert(value_node, (*key, name), lines, path)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(item, (*key, i), lines, path) for i, item in enumerate(node.value)]
    return yaml.SafeLoader("").construct_object(node)


class ProblemReader:
    """Base of the file readers: collects every problem, each with file, line and key."""

    def __init__(self, source: Path, lines: LineMap) -> None:
        self.source = source
        self.lines = lines
        self.problems: list[str] = []

    def problem(self, key: KeyPath, text: str) -> None:
        self.problems.append(f"{self.lines.where(key)}: {text}")

    def unknown_keys(self, data: dict[str, Any], allowed: set[str], key: KeyPath) -> None:
        for name in data:
            if name not in allowed:
                self.problem((*key, name), f"unknown key; accepted: {', '.join(sorted(allowed))}")
