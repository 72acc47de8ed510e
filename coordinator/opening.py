"""Connections to a campaign database, opened for one of three uses, and the check that
a database is the campaign's: writing (the coordinator), reading while it writes
(`table`, `plot`, `select`), and maintenance without the campaign file (`exclude-worker`).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from cornerfarm.common.campaign.fingerprint import changes, fingerprint_body, legacy_digest
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import StoreError
from cornerfarm.coordinator.schema import SCHEMA, SCHEMA_VERSION, read_as_current

BUSY_TIMEOUT_MS = 5000
"""How long a connection waits for another's lock before it fails."""


def _writer(path: Path | str) -> sqlite3.Connection:
    """A connection whose every commit is on disk when it returns."""
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    conn.execute("PRAGMA synchronous=FULL")
    conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    return conn


def writable(path: Path) -> sqlite3.Connection:
    """The coordinator's connection: WAL, every commit synchronous, the tables made."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        conn = _writer(path)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.executescript(SCHEMA)
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{path}: cannot open as a campaign database: {exc}") from exc
    return conn


def read_only(path: Path) -> sqlite3.Connection:
    """A reader's connection; an older schema is read as the current one."""
    if not Path(path).exists():
        raise StoreError(f"{path}: no such campaign database")
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, check_same_thread=False)
        conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        conn.execute("SELECT value FROM meta WHERE key = 'fingerprint'").fetchone()
        read_as_current(conn)
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{path}: not a campaign database: {exc}") from exc
    return conn


def for_maintenance(path: Path) -> sqlite3.Connection:
    """A writer's connection to an existing database of this cornerfarm's schema."""
    if not Path(path).is_file():
        raise StoreError(f"{path}: no such campaign database")
    try:
        conn = _writer(path)
        found = conn.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{path}: not a campaign database: {exc}") from exc
    if found is None or found[0] != str(SCHEMA_VERSION):
        conn.close()
        raise StoreError(
            f"{path} has database schema {None if found is None else found[0]!r}, this "
            f"cornerfarm writes {SCHEMA_VERSION}: resume it once with `cornerfarm "
            "coordinator` (which upgrades it), or use the cornerfarm that wrote it"
        )
    return conn


def check_campaign(conn: sqlite3.Connection, path: Path, existing: str, campaign: Campaign) -> None:
    """Refuse a database whose fingerprint `existing` is not `campaign`'s, naming each
    changed setting (a schema-1 database carries the older, narrower fingerprint)."""
    stored = _meta(conn, "fingerprint_body")
    if existing == campaign.fingerprint or (stored is None and existing == legacy_digest(campaign)):
        return
    name = _meta(conn, "campaign")
    if stored is not None and name == campaign.name:
        changed = changes(json.loads(stored), fingerprint_body(campaign))
        raise StoreError(
            f"{path} holds campaign {campaign.name!r} with other settings; resuming "
            "it would mix games of two campaigns. Changed since it was created:\n  "
            + "\n  ".join(changed)
            + "\nPut the settings back, or use another store path for the new campaign."
        )
    raise StoreError(
        f"{path} holds campaign {name!r} (fingerprint {existing}), not this campaign "
        f"{campaign.name!r} (fingerprint {campaign.fingerprint}): use another store path "
        "or remove it"
    )


def _meta(conn: sqlite3.Connection, key: str) -> str | None:
    row = conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
    return None if row is None else row[0]
