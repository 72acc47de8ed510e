"""Running a campaign as a process: store, bus node, signals, the final table."""

from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path
from typing import Any

from cornerfarm.common.bus import BusConfig
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import BusError, Interrupted
from cornerfarm.coordinator.node import CoordinatorNode, CoordinatorOptions
from cornerfarm.coordinator.selector_desk import Selector
from cornerfarm.coordinator.store import Store
from cornerfarm.coordinator.table import association_table

log = logging.getLogger(__name__)


WRITTEN_BY = "written_by"
"""Meta key marking a database `cornerfarm demo` made, which the next demo may replace."""
DEMO = "cornerfarm demo"


def open_store(campaign: Campaign, path: Path, demo: bool = False) -> Store:
    """The campaign's database, created or resumed (StoreError if it is another's). A
    coordinator's (not `demo`) loses the demo's mark: the games it adds are kept."""
    store = Store.create_or_resume(Path(path), campaign)
    if demo or store.meta(WRITTEN_BY) is not None:
        with store.transaction():
            if demo:
                store.set_meta(WRITTEN_BY, DEMO)
            else:
                store.clear_meta(WRITTEN_BY)
    return store


def run_coordinator(
    campaign: Campaign,
    db_path: Path,
    bus: BusConfig,
    serve: bool = False,
    selector: Selector | None = None,
) -> dict[str, Any]:
    """Run until every cluster is finished (or SIGTERM/SIGINT); return the association table.
    With `serve`, keep serving the table, and the Selector if one is given (the command
    line's: `cornerfarm.selector`)."""
    fresh = not Path(db_path).exists()
    store = open_store(campaign, db_path)
    signalled: list[int] = []
    unused = False
    try:
        options = CoordinatorOptions(serve=serve, selector=selector if serve else None)
        node = CoordinatorNode(campaign, store, bus, options)
        if threading.current_thread() is threading.main_thread():

            def on_signal(signum: int, frame: object) -> None:
                log.info("coordinator: signal %d, stopping (state is in %s)", signum, db_path)
                signalled.append(signum)
                node.stop()

            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)
        node.run()
        if signalled and not node.engine.finished:
            raise Interrupted(
                f"interrupted by signal {signalled[0]} before campaign {campaign.name!r} "
                f"ended; every folded game is in {db_path}: resumable with the same command"
            )
        return association_table(store, campaign.decision.mass)
    except BusError:  # it never started: a database it just made holds nothing
        unused = fresh and not store.ledger_sums()
        raise
    finally:
        store.close()
        if unused:
            for suffix in ("", "-wal", "-shm", "-journal"):
                Path(f"{db_path}{suffix}").unlink(missing_ok=True)
