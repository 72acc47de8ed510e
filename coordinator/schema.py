"""The campaign database's layout: its tables, its version, its rows and the job counts.

`store.Store` reads and writes it; this module says what is there.
"""

from __future__ import annotations

import json
import sqlite3
from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from cornerfarm.common.campaign.fingerprint import fingerprint_body
from cornerfarm.common.campaign.model import Campaign

SCHEMA_VERSION = 6
"""1: a job dropped when its cluster finished was state 'failed' with last_error
'cluster finished', and the fingerprint covered names and corner kicks only; 2: such a
job is 'cancelled', and meta 'fingerprint_body' holds every decisive setting
(`common/campaign/fingerprint.py`); 3: a rejections row has a `count` (a summary row
stands for many refusals, `coordinator/rejections.py`), and a job its `turn` (its place
among its cluster's jobs: queued jobs are leased by turn, so clusters take turns); 4: an
opponent has its compressed `positions` (JSON {"points", "error"}) and meta 'distance'
says which distance placed teams (absent: 'blocks'); 5: a leased job holds its attempt's
secret `token`, a ledger row whether it is `excluded` (its worker's results taken out of
the posteriors), and the tables `pins` (what results must have been played with) and
`excluded_workers`; 6: the table `pairings` holds every played opponent's cluster key
in every situation the campaign studies (`common/situations.py`; corner kicks' keys are
the bare cluster names), `situation_members` the clusters file's teams of each set play
other than corners (cluster, defence), meta 'situation_clusterings' those clusterings'
settings. An older database is upgraded in place when a coordinator resumes it with the
campaign that made it (`upgrade`, `Store._upgrade`)."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS formations (name TEXT PRIMARY KEY, position INTEGER, spec TEXT);
CREATE TABLE IF NOT EXISTS opponents (
    name TEXT PRIMARY KEY, cluster TEXT, position INTEGER, spec TEXT,
    distribution TEXT, corners INTEGER, played INTEGER DEFAULT 1, positions TEXT);
CREATE TABLE IF NOT EXISTS jobs (
    job_id TEXT PRIMARY KEY, seq INTEGER UNIQUE, cluster TEXT, formation TEXT,
    opponent TEXT, seed INTEGER, attempt INTEGER, state TEXT, worker TEXT,
    lease_expires REAL, failures INTEGER DEFAULT 0, last_error TEXT,
    created REAL, updated REAL, turn INTEGER, token TEXT);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, seq);
CREATE INDEX IF NOT EXISTS jobs_worker ON jobs (worker, state);
CREATE INDEX IF NOT EXISTS jobs_pairing ON jobs (cluster, formation, opponent);
CREATE TABLE IF NOT EXISTS ledger (
    job_id TEXT PRIMARY KEY, attempt INTEGER, cluster TEXT, formation TEXT,
    opponent TEXT, n INTEGER, k INTEGER, outcomes TEXT, worker TEXT, provenance TEXT,
    folded_at REAL, excluded INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS posteriors (
    cluster TEXT, formation TEXT, games INTEGER, n INTEGER, k INTEGER,
    PRIMARY KEY (cluster, formation));
CREATE TABLE IF NOT EXISTS decided (
    cluster TEXT, better TEXT, worse TEXT, verdict TEXT, detail TEXT, decided_at REAL,
    PRIMARY KEY (cluster, better, worse));
CREATE TABLE IF NOT EXISTS association (
    cluster TEXT PRIMARY KEY, formation TEXT, mean REAL, hdi_lo REAL, hdi_hi REAL,
    ratio REAL, games INTEGER, status TEXT, reason TEXT, ranking TEXT);
CREATE TABLE IF NOT EXISTS flagged (
    cluster TEXT, formation TEXT, opponent TEXT, reason TEXT, at REAL,
    PRIMARY KEY (cluster, formation, opponent));
CREATE TABLE IF NOT EXISTS rejections (
    at REAL, key TEXT, reason TEXT, count INTEGER NOT NULL DEFAULT 1);
CREATE TABLE IF NOT EXISTS pins (
    item TEXT PRIMARY KEY, value TEXT NOT NULL, worker TEXT, job_id TEXT, at REAL);
CREATE TABLE IF NOT EXISTS excluded_workers (
    worker TEXT PRIMARY KEY, games INTEGER, reason TEXT, at REAL);
CREATE TABLE IF NOT EXISTS pairings (
    opponent TEXT, cluster TEXT, seq INTEGER, PRIMARY KEY (opponent, cluster));
CREATE TABLE IF NOT EXISTS situation_members (
    name TEXT, situation TEXT, cluster TEXT, corners INTEGER, positions TEXT,
    PRIMARY KEY (name, situation));
"""

INDEXES = "CREATE INDEX IF NOT EXISTS jobs_turn ON jobs (state, turn, seq);"
"""Indexes on columns an older database gains only when it is upgraded."""


class JobState(StrEnum):
    """Where a job is: queued -> leased -> done, or back to queued (lease lost, a failed
    attempt), failed (too many failed attempts), cancelled (its cluster finished first)."""

    QUEUED = "queued"
    LEASED = "leased"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


JOB_STATES = tuple(JobState)
SELECT_JOBS = (
    "SELECT job_id, seq, cluster, formation, opponent, seed, attempt, state, worker,"
    " lease_expires, failures, token FROM jobs"
)
"""The columns of a JobRow, in its order."""
LIVE_STATES = (JobState.QUEUED, JobState.LEASED)
"""A job in these states is in flight: it will be played and folded."""


@dataclass(frozen=True)
class JobRow:
    job_id: str
    seq: int
    cluster: str
    formation: str
    opponent: str
    seed: int
    attempt: int
    state: JobState
    worker: str | None
    lease_expires: float | None
    failures: int
    token: str | None = field(default=None, repr=False, compare=False)
    """The leased attempt's secret (None unless leased): never printed, never published."""


@dataclass(frozen=True)
class LedgerEntry:
    job_id: str
    attempt: int
    cluster: str
    formation: str
    opponent: str
    n: int
    k: int
    outcomes: dict[str, int]
    worker: str
    provenance: dict[str, Any]
    excluded: bool = False


@dataclass(frozen=True)
class OpponentRow:
    """One team of the campaign: an opponent it plays, or a member of a cluster it does
    not play (kept for the Selector), with the defence the clusters file stored."""

    name: str
    cluster: str
    played: bool
    distribution: tuple[float, ...] | None = None
    corners: int | None = None
    positions: tuple[tuple[float, float], ...] = ()
    position_error: float = 0.0


@dataclass
class JobCounts:
    """The job table's counts that the hot path asks for, kept in memory.

    COUNT queries over the jobs table grow with the campaign; these counters cost O(1)
    per step. The state thread is the store's only writer, so it keeps them in step
    with every write; they are rebuilt from the table on open and after a rollback
    (`Store.recount`), and a test holds them equal to the SQL counts.
    """

    by_state: Counter[str] = field(default_factory=Counter)
    live: Counter[tuple[str, str]] = field(default_factory=Counter)
    """(cluster, formation) -> jobs queued or leased."""
    live_by_team: Counter[tuple[str, str, str]] = field(default_factory=Counter)
    """(cluster, formation, opponent) -> jobs queued or leased."""
    created: Counter[tuple[str, str, str]] = field(default_factory=Counter)
    """(cluster, formation, opponent) -> jobs ever created, in any state."""
    created_by_formation: Counter[tuple[str, str]] = field(default_factory=Counter)
    created_by_cluster: Counter[str] = field(default_factory=Counter)
    """cluster -> jobs ever created: the next job's turn."""
    failed_attempts: Counter[tuple[str, str]] = field(default_factory=Counter)
    """(cluster, formation) -> games played that failed (each attempt counts once)."""
    flagged: dict[str, dict[tuple[str, str], str]] = field(default_factory=dict)
    """cluster -> (formation, opponent) -> why: pairings whose games failed too often."""
    next_seq: int = 0

    def add(self, cluster: str, formation: str, opponent: str, state: str, count: int = 1) -> None:
        """`count` jobs of one pairing, created in `state`."""
        self.by_state[state] += count
        self.created[(cluster, formation, opponent)] += count
        self.created_by_formation[(cluster, formation)] += count
        self.created_by_cluster[cluster] += count
        if state in LIVE_STATES:
            self.live[(cluster, formation)] += count
            self.live_by_team[(cluster, formation, opponent)] += count

    def move(self, job: JobRow, to: str) -> None:
        """One job goes from the state `job` says to state `to`."""
        self.by_state[job.state] -= 1
        self.by_state[to] += 1
        was_live, is_live = job.state in LIVE_STATES, to in LIVE_STATES
        if was_live != is_live:
            step = 1 if is_live else -1
            self.live[(job.cluster, job.formation)] += step
            self.live_by_team[(job.cluster, job.formation, job.opponent)] += step


def upgrade(conn: sqlite3.Connection, found: int) -> list[str]:
    """Bring a database of an older schema to SCHEMA_VERSION; what was done, for the log.

    Inside the caller's transaction. A newer or unknown version is the caller's refusal.
    """
    done = []
    if found < 2:
        cur = conn.execute(
            "UPDATE jobs SET state = 'cancelled'"
            " WHERE state = 'failed' AND last_error = 'cluster finished'"
        )
        done.append(f"schema 1 -> 2: {cur.rowcount} jobs of finished clusters now 'cancelled'")
    columns = {row[1] for row in conn.execute("PRAGMA table_info(rejections)")}
    if found < 3 and "count" not in columns:
        conn.execute("ALTER TABLE rejections ADD COLUMN count INTEGER NOT NULL DEFAULT 1")
        done.append("schema 2 -> 3: rejections are counted per row")
    columns = {row[1] for row in conn.execute("PRAGMA table_info(jobs)")}
    if found < 3 and "turn" not in columns:
        conn.execute("ALTER TABLE jobs ADD COLUMN turn INTEGER")
    if found < 3:
        conn.execute(
            "UPDATE jobs SET turn = ranked.turn FROM (SELECT job_id, ROW_NUMBER() OVER"
            " (PARTITION BY cluster ORDER BY seq) - 1 AS turn FROM jobs) AS ranked"
            " WHERE jobs.job_id = ranked.job_id"
        )
        done.append("schema 2 -> 3: every job has its turn within its cluster")
    columns = {row[1] for row in conn.execute("PRAGMA table_info(opponents)")}
    if found < 4 and "positions" not in columns:
        conn.execute("ALTER TABLE opponents ADD COLUMN positions TEXT")
        done.append("schema 3 -> 4: opponents can hold their defenders' positions")
    if found < 5:
        done += _upgrade_to_5(conn)
    if found < 6:
        conn.execute(FILL_PAIRINGS)
        done.append("schema 5 -> 6: every opponent's cluster kept per situation (corners)")
    set_meta(conn, "schema", str(SCHEMA_VERSION))
    return done


FILL_PAIRINGS = (
    "INSERT OR IGNORE INTO pairings SELECT name, cluster, position FROM opponents WHERE played = 1"
)
"""A corner-only database's pairings: each played opponent in its one cluster."""


def _upgrade_to_5(conn: sqlite3.Connection) -> list[str]:
    """Lease tokens and excluded results. A game leased by an older coordinator has no
    token its result could carry: it is handed out again."""
    done = []
    if "token" not in {row[1] for row in conn.execute("PRAGMA table_info(jobs)")}:
        conn.execute("ALTER TABLE jobs ADD COLUMN token TEXT")
    if "excluded" not in {row[1] for row in conn.execute("PRAGMA table_info(ledger)")}:
        conn.execute("ALTER TABLE ledger ADD COLUMN excluded INTEGER NOT NULL DEFAULT 0")
    cur = conn.execute(
        "UPDATE jobs SET state = 'queued', worker = NULL, lease_expires = NULL,"
        " last_error = 'leased before lease tokens: handed out again'"
        " WHERE state = 'leased' AND token IS NULL"
    )
    done.append(
        f"schema 4 -> 5: leases carry a secret token; {cur.rowcount} games leased without one "
        "are handed out again"
    )
    return done


def read_as_current(conn: sqlite3.Connection) -> None:
    """Let a read-only connection to an older database read as this schema: what it lacks
    is shadowed by temporary views and empty tables (SQLite looks up a name in `temp`
    first), so `table --db` and the Selector read a database no coordinator upgraded."""

    def columns(table: str) -> list[str]:
        return [row[1] for row in conn.execute(f"PRAGMA main.table_info({table})")]

    if "excluded" not in columns("ledger"):
        conn.execute("CREATE TEMP VIEW ledger AS SELECT *, 0 AS excluded FROM main.ledger")
    jobs = columns("jobs")
    if "token" not in jobs:
        lacking = ", NULL AS turn" if "turn" not in jobs else ""
        conn.execute(f"CREATE TEMP VIEW jobs AS SELECT *{lacking}, NULL AS token FROM main.jobs")
    if not columns("pairings"):
        conn.execute(
            "CREATE TEMP VIEW pairings AS SELECT name AS opponent, cluster, position AS seq"
            " FROM main.opponents WHERE played = 1"
        )
    for table in ("pins", "excluded_workers", "situation_members"):
        if not columns(table):
            body = SCHEMA.split(f"CREATE TABLE IF NOT EXISTS {table} (", 1)[1].split(");", 1)[0]
            conn.execute(f"CREATE TEMP TABLE {table} ({body})")


def set_meta(conn: sqlite3.Connection, key: str, value: str) -> None:
    conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))


def write_fingerprint(conn: sqlite3.Connection, campaign: Campaign) -> None:
    """What binds the database to its campaign: the hash and the settings it hashes."""
    set_meta(conn, "fingerprint", campaign.fingerprint)
    set_meta(conn, "fingerprint_body", json.dumps(fingerprint_body(campaign)))


def write_campaign(conn: sqlite3.Connection, campaign: Campaign, created: float) -> None:
    """A new database's first rows: the campaign's meta, formations, opponents and empty
    posteriors (inside the caller's transaction)."""
    set_meta(conn, "schema", str(SCHEMA_VERSION))
    set_meta(conn, "campaign", campaign.name)
    write_fingerprint(conn, campaign)
    set_meta(conn, "created", str(created))
    set_meta(conn, "prior", json.dumps(list(campaign.decision.prior)))
    set_meta(conn, "mass", json.dumps(campaign.decision.mass))
    for i, f in enumerate(campaign.formations):
        conn.execute("INSERT INTO formations VALUES (?, ?, ?)", (f.name, i, json.dumps(f.spec)))
    for i, o in enumerate((*campaign.opponents, *campaign.members)):
        conn.execute(
            "INSERT INTO opponents VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (
                o.name,
                o.cluster,
                i,
                json.dumps(o.spec),
                json.dumps(list(o.distribution)) if o.distribution else None,
                o.corners,
                1 if i < len(campaign.opponents) else 0,
                json.dumps({"points": [list(p) for p in o.positions], "error": o.position_error})
                if o.positions
                else None,
            ),
        )
    if campaign.partition is not None:
        set_meta(conn, "partition", json.dumps(campaign.partition))
    if campaign.threshold is not None:
        set_meta(conn, "threshold", json.dumps(campaign.threshold))
    if campaign.distance is not None:
        set_meta(conn, "distance", campaign.distance)
    pairings = [(o.name, c) for c in campaign.clusters for o in campaign.opponents_of(c)]
    for cluster in campaign.clusters:
        for f in campaign.formations_of(cluster):
            conn.execute("INSERT INTO posteriors VALUES (?, ?, 0, 0, 0)", (cluster, f.name))
    conn.executemany(
        "INSERT INTO pairings VALUES (?, ?, ?)",
        [(name, cluster, seq) for seq, (name, cluster) in enumerate(pairings)],
    )
    write_situation_members(conn, campaign)


def write_situation_members(conn: sqlite3.Connection, campaign: Campaign) -> None:
    """The clusters file's teams of every set play other than corners, for the Selector."""
    for situation, members in campaign.situation_members.items():
        for o in members:
            positions = {"points": [list(p) for p in o.positions], "error": o.position_error}
            conn.execute(
                "INSERT INTO situation_members VALUES (?, ?, ?, ?, ?)",
                (o.name, str(situation), o.cluster, o.corners, json.dumps(positions)),
            )
    if campaign.situation_clusterings:
        body = {str(s): c for s, c in campaign.situation_clusterings.items()}
        set_meta(conn, "situation_clusterings", json.dumps(body))
