"""The layout's rules (docs/architecture.md), checked on every import of every module.

Imports are read by `tests/archkit.py`: relative ones resolved, function-local ones
counted (a cycle hidden inside a function is still a cycle). Each rule has a case below
showing that it catches a break, and docs/architecture.md's generated part (every
module, its lines, what each part imports) must be the code's.
"""

from __future__ import annotations

import pytest

from . import archkit
from .archkit import Import, read_imports

CLOCK_AND_IO = {"zenoh", "sqlite3", "subprocess", "time", "datetime", "socket", "signal"}
"""Nothing below common/ talks to the bus, a database, a process or the clock."""
COMMON_IO = ("cornerfarm.common.bus", "cornerfarm.common.sqlite")
"""common's two I/O modules: the thin Zenoh layer and the SQLite transaction helper."""
STATS_ALSO = {"os", "io", "pathlib", "shutil", "threading", "multiprocessing", "concurrent"}
"""common/stats/ is mathematics only: not even files or threads."""

COMMON_LAYERS = (
    ("cornerfarm.common", "cornerfarm.common.errors", "cornerfarm.common.situations"),
    (
        "cornerfarm.common.messages",
        "cornerfarm.common.keys",
        "cornerfarm.common.yamlsource",
        "cornerfarm.common.sqlite",
    ),
    ("cornerfarm.common.stats",),
    ("cornerfarm.common.opponents",),
    ("cornerfarm.common.campaign",),
    ("cornerfarm.common.bus", "cornerfarm.common.roster", "cornerfarm.common.progress"),
)
"""common's parts from the bottom up: each imports only the layers below it and its own."""
SELECTOR_READS = (
    "cornerfarm.coordinator.store",
    "cornerfarm.coordinator.table",
    "cornerfarm.coordinator.teamtable",
    "cornerfarm.coordinator.schema",
)
"""What the Selector may read of the coordinator: the campaign database, through the store."""

MODULES = archkit.modules()


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _layer(module: str) -> int | None:
    """The index in COMMON_LAYERS of a common module's layer (None outside common)."""
    best: tuple[int, int] | None = None
    for index, layer in enumerate(COMMON_LAYERS):
        for part in layer:
            exact = part == "cornerfarm.common"  # the package itself, not all of common
            inside = (module == part) if exact else _within(module, part)
            if inside and (best is None or len(part) > best[1]):
                best = (index, len(part))
    return None if best is None else best[0]


def _broken(module: str, imported: str) -> str | None:
    """The rule that `module` importing `imported` breaks, if any."""
    top = imported.split(".")[0]
    if _within(module, "cornerfarm.common"):
        for other in ("coordinator", "worker", "selector", "cli"):
            if _within(imported, f"cornerfarm.{other}"):
                return f"common never imports {other}"
        if top in CLOCK_AND_IO and module not in COMMON_IO:
            return f"common does no I/O of this kind ({top}) outside {', '.join(COMMON_IO)}"
        mine, theirs = _layer(module), _layer(imported)
        if mine is not None and theirs is not None and theirs > mine:
            return (
                f"common's order: {imported} sits above {module} "
                "(errors/situations, then messages/keys/yamlsource/sqlite, stats, opponents, "
                "campaign, "
                "bus/roster/progress)"
            )
    if _within(module, "cornerfarm.common.stats") and top in STATS_ALSO:
        return f"common.stats is pure ({top})"
    if _within(module, "cornerfarm.worker") and _within(imported, "cornerfarm.coordinator"):
        return "worker and coordinator meet only through wire messages"
    if _within(module, "cornerfarm.coordinator") and _within(imported, "cornerfarm.worker"):
        return "worker and coordinator meet only through wire messages"
    if _within(module, "cornerfarm.coordinator") and _within(imported, "cornerfarm.selector"):
        return "the coordinator is handed the Selector by the command line, never imports it"
    if _within(module, "cornerfarm.selector"):
        if _within(imported, "cornerfarm.worker"):
            return "the Selector never imports the worker"
        if _within(imported, "cornerfarm.coordinator") and not any(
            _within(imported, allowed) for allowed in SELECTOR_READS
        ):
            return (
                f"the Selector reads the coordinator's database only ({', '.join(SELECTOR_READS)})"
            )
    if _within(module, "cornerfarm.worker") and _within(imported, "cornerfarm.selector"):
        return "the worker never imports the Selector"
    for backend in ("cornerfarm.worker.backends", "cornerfarm.worker.rcss"):
        package = imported in MODULES and MODULES[imported].is_package
        if _within(module, backend) and archkit.unit(imported, package) == "cornerfarm.worker":
            return "a backend never imports the worker around it"
    if not _within(module, "cornerfarm.cli") and _within(imported, "cornerfarm.cli"):
        return "only the command line imports cli"
    return None


def test_the_layout_is_found() -> None:
    assert "cornerfarm.common.stats.judge" in MODULES
    assert "cornerfarm.coordinator.engine" in MODULES
    assert "cornerfarm.selector.placement" in MODULES
    assert len(MODULES) > 100


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_one_way(module: str) -> None:
    problems = [
        f"{module}:{i.line} imports {i.name}: {rule}"
        for i in MODULES[module].imports
        if (rule := _broken(module, i.name)) is not None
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
        ("cornerfarm.common.stats.planner", "cornerfarm.common.campaign.model", "order"),
        ("cornerfarm.common.stats.beta", "cornerfarm.common.opponents.emd", "order"),
        ("cornerfarm.common.campaign.model", "cornerfarm.common.bus", "order"),
        ("cornerfarm.common.errors", "cornerfarm.common.messages", "order"),
        ("cornerfarm.common.messages", "cornerfarm.common.stats.beta", "order"),
        ("cornerfarm.worker.preflight", "cornerfarm.coordinator.engine", "wire messages"),
        ("cornerfarm.coordinator.service", "cornerfarm.worker.rcss.settings", "wire messages"),
        ("cornerfarm.coordinator.node", "cornerfarm.cli.main", "only the command line"),
        ("cornerfarm.coordinator.service", "cornerfarm.selector.data", "handed the Selector"),
        ("cornerfarm.selector.data", "cornerfarm.coordinator.engine", "database only"),
        ("cornerfarm.selector.live", "cornerfarm.worker.rcss.monitor", "never imports the worker"),
        ("cornerfarm.worker.node", "cornerfarm.selector.live", "never imports the Selector"),
        ("cornerfarm.worker.rcss.game", "cornerfarm.worker.node", "around it"),
        ("cornerfarm.worker.backends.synthetic", "cornerfarm.worker", "around it"),
    ],
)
def test_the_rules_would_catch_a_break(module: str, imported: str, rule: str) -> None:
    broken = _broken(module, imported)
    assert broken is not None and rule in broken


def test_what_is_allowed_stays_allowed() -> None:
    """The exceptions the rules make, by name, so a stricter rule cannot slip in unseen."""
    assert _broken("cornerfarm.common.bus", "zenoh") is None
    assert _broken("cornerfarm.common.sqlite", "sqlite3") is None
    assert _broken("cornerfarm.common.bus", "cornerfarm.common.campaign.model") is None
    assert _broken("cornerfarm.common.campaign.loader", "cornerfarm.common.stats.policy") is None
    assert _broken("cornerfarm.selector.data", "cornerfarm.coordinator.store") is None
    assert _broken("cornerfarm.worker.rcss.backend", "cornerfarm.worker.backends.base") is None


def test_relative_and_function_local_imports_are_read() -> None:
    """`from ..worker import spool` inside a function of coordinator/engine.py is seen,
    resolved, and breaks the rule."""
    source = "import json\n\ndef f():\n    from ..worker import spool\n    from . import store\n"
    known = {"cornerfarm.worker.spool", "cornerfarm.coordinator.store"}
    found = read_imports("cornerfarm.coordinator.engine", False, source, known)
    assert found == (
        Import("json", 1, False),
        Import("cornerfarm.worker.spool", 4, True),
        Import("cornerfarm.coordinator.store", 5, True),
    )
    assert "wire messages" in (_broken("cornerfarm.coordinator.engine", found[1].name) or "")
    package = read_imports("cornerfarm.worker.rcss", True, "from .game import Game\n", set())
    assert package == (Import("cornerfarm.worker.rcss.game", 1, False),)


def test_no_module_imports_another_that_imports_it_back() -> None:
    found = archkit.cycles(archkit.module_graph(MODULES))
    assert not found, "import cycles between modules:\n" + "\n".join(map(str, found))


def test_no_package_imports_another_that_imports_it_back() -> None:
    found = archkit.cycles(archkit.unit_graph(MODULES))
    assert not found, "import cycles between packages:\n" + "\n".join(map(str, found))


def test_a_cycle_would_be_found() -> None:
    assert archkit.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    graph = archkit.module_graph(MODULES)
    graph["cornerfarm.common.stats.beta"].add("cornerfarm.common.stats.judge")  # judge -> beta
    assert any("cornerfarm.common.stats.beta" in c for c in archkit.cycles(graph))
    units = archkit.unit_graph(MODULES)
    units["cornerfarm.common.stats"].add("cornerfarm.common.campaign")
    assert ["cornerfarm.common.campaign", "cornerfarm.common.stats"] in archkit.cycles(units)


def test_the_documented_layout_is_the_code() -> None:
    text = archkit.DOC.read_text()
    documented = archkit.documented(text)
    assert documented is not None, f"{archkit.DOC}: the generated part's markers are missing"
    assert documented == archkit.generated(MODULES), (
        "docs/architecture.md is not the code's layout: run `python -m tests.archkit --write`"
    )


def test_long_modules_say_why_and_none_is_too_long() -> None:
    reasons = archkit.long_module_reasons(archkit.DOC.read_text())
    lines = {m.relative: m.lines for m in MODULES.values()}
    too_long = {p: n for p, n in lines.items() if n > archkit.MAX_LINES}
    assert not too_long, f"over {archkit.MAX_LINES} lines: {too_long}"
    unexplained = {p: n for p, n in lines.items() if n > archkit.LONG_LINES and p not in reasons}
    assert not unexplained, f"over {archkit.LONG_LINES} lines with no reason: {unexplained}"
    stale = {p for p in reasons if lines.get(p, 0) <= archkit.LONG_LINES}
    assert not stale, f"reasons for modules that are not long (any more): {stale}"


def test_every_module_says_what_it_is() -> None:
    missing = sorted(m.relative for m in MODULES.values() if not m.summary)
    assert not missing, f"modules without a docstring: {missing}"
