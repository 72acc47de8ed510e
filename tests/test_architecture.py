"""The layout's rules (docs/architecture.md), checked on every import of every module.

Function-local imports count too: a cycle hidden inside a function is still a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PARTS = ("common", "coordinator", "worker", "cli")

CLOCK_AND_IO = {"zenoh", "sqlite3", "subprocess", "time", "datetime", "socket", "signal"}
"""Nothing below common/ talks to the bus, a database, a process or the clock."""
COMMON_IO = ("cornerfarm.common.bus", "cornerfarm.common.sqlite")
"""common's two I/O modules: the thin Zenoh layer and the SQLite transaction helper."""
STATS_ALSO = {"os", "io", "pathlib", "shutil", "threading", "multiprocessing", "concurrent"}
"""common/stats/ is mathematics only: not even files or threads."""


def _modules() -> list[tuple[str, Path]]:
    out = []
    for part in PARTS:
        for path in sorted((ROOT / part).rglob("*.py")):
            relative = path.relative_to(ROOT).with_suffix("")
            out.append((".".join(("cornerfarm", *relative.parts)), path))
    return out


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


MODULES = _modules()


def test_the_layout_is_found() -> None:
    found = {name for name, _ in MODULES}
    assert "cornerfarm.common.stats.judge" in found
    assert "cornerfarm.coordinator.engine" in found
    assert len(found) > 60


def _broken(module: str, imported: str) -> str | None:
    """The rule that `module` importing `imported` breaks, if any."""
    top = imported.split(".")[0]
    if _within(module, "cornerfarm.common"):
        for other in ("coordinator", "worker", "cli"):
            if _within(imported, f"cornerfarm.{other}"):
                return f"common never imports {other}"
        if top in CLOCK_AND_IO and module not in COMMON_IO:
            return f"common does no I/O of this kind ({top}) outside {', '.join(COMMON_IO)}"
    if _within(module, "cornerfarm.common.stats") and top in STATS_ALSO:
        return f"common.stats is pure ({top})"
    if _within(module, "cornerfarm.worker") and _within(imported, "cornerfarm.coordinator"):
        return "worker and coordinator meet only through wire messages"
    if _within(module, "cornerfarm.coordinator") and _within(imported, "cornerfarm.worker"):
        return "worker and coordinator meet only through wire messages"
    if not _within(module, "cornerfarm.cli") and _within(imported, "cornerfarm.cli"):
        return "only the command line imports cli"
    return None


@pytest.mark.parametrize("module,path", MODULES, ids=[name for name, _ in MODULES])
def test_imports_go_one_way(module: str, path: Path) -> None:
    problems = [
        f"{module} imports {name}: {rule}"
        for name in sorted(_imports(path))
        if (rule := _broken(module, name)) is not None
    ]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    "module,imported,rule",
    [
        ("cornerfarm.common.stats.planner", "cornerfarm.coordinator.store", "common never"),
        ("cornerfarm.common.stats.judge", "time", "no I/O"),
        ("cornerfarm.common.messages", "sqlite3", "no I/O"),
        ("cornerfarm.common.opponents.emd", "zenoh", "no I/O"),
        ("cornerfarm.common.stats.beta", "pathlib", "pure"),
        ("cornerfarm.worker.preflight", "cornerfarm.coordinator.engine", "wire messages"),
        ("cornerfarm.coordinator.service", "cornerfarm.worker.rcss.settings", "wire messages"),
        ("cornerfarm.coordinator.node", "cornerfarm.cli.main", "only the command line"),
    ],
)
def test_the_rules_would_catch_a_break(module: str, imported: str, rule: str) -> None:
    broken = _broken(module, imported)
    assert broken is not None and rule in broken


def test_common_bus_and_sqlite_are_the_only_io_in_common() -> None:
    """The bus and the SQLite helper are common's two I/O modules, by name."""
    assert _broken("cornerfarm.common.bus", "zenoh") is None
    assert _broken("cornerfarm.common.sqlite", "sqlite3") is None
