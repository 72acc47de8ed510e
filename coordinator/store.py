"""The campaign database (SQLite, WAL): every piece of the coordinator's state.

One writer (the coordinator's state thread) and any number of read-only readers
(`cornerfarm table`, `plot`, `select`). A result is folded by inserting it into the
ledger, whose primary key is the job id, and adding it to the posterior counts in the
same transaction: a job can be folded once only, and the posteriors always equal the
ledger's sums. Commits use synchronous=FULL, so a fold is on disk before it is acked.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from cornerfarm.common import sqlite
from cornerfarm.common.campaign.model import Campaign
from cornerfarm.common.errors import StoreError
from cornerfarm.common.stats.association import Association, AssociationReason
from cornerfarm.common.stats.policy import DEFAULT_MASS, DEFAULT_PRIOR
from cornerfarm.coordinator import opening
from cornerfarm.coordinator.jobtable import JobTable
from cornerfarm.coordinator.pintable import PinTable
from cornerfarm.coordinator.schema import (  # noqa: F401 (the store's API)
    INDEXES,
    JOB_STATES,
    LIVE_STATES,
    SCHEMA,
    SCHEMA_VERSION,
    SELECT_JOBS,
    JobCounts,
    JobRow,
    JobState,
    LedgerEntry,
    OpponentRow,
    read_as_current,
    set_meta,
    upgrade,
    write_campaign,
    write_fingerprint,
)
from cornerfarm.coordinator.teamtable import TeamTable

if TYPE_CHECKING:
    from cornerfarm.common.stats.beta import BetaPosterior

Key = TypeVar("Key", bound=tuple[str, ...])

log = logging.getLogger(__name__)

ASSOCIATION_STATUS = "best"
"""The association table's status column (read by the Selector): always the chosen one."""


class Store:
    """The campaign database. Open with `Store.create_or_resume` or `Store.read_only`."""

    resumed = False
    """Whether `create_or_resume` found the campaign's database already there."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn = conn
        self.path = path
        self.jobs = JobTable(conn)
        """The jobs and their counts (`coordinator/jobtable.py`)."""
        self.pins = PinTable(conn)
        """What results must have been played with (`coordinator/pintable.py`)."""
        self.teams = TeamTable(conn, path)
        """The campaign's formations and opponents (`coordinator/teamtable.py`)."""

    # -- opening ---------------------------------------------------------------------
    @classmethod
    def create_or_resume(cls, path: Path, campaign: Campaign) -> Store:
        """Open the campaign's database, creating it; refuse one of another campaign."""
        store = cls(opening.writable(path), path)
        existing = store.meta("fingerprint")
        if existing is None:
            store._initialise(campaign)
        else:
            store.resumed = True
            opening.check_campaign(store.conn, path, existing, campaign)
            store._upgrade(campaign)
        store.conn.executescript(INDEXES)
        return store

    @classmethod
    def read_only(cls, path: Path) -> Store:
        """Open for reading while a coordinator may be writing."""
        return cls(opening.read_only(path), Path(path))

    @classmethod
    def for_maintenance(cls, path: Path) -> Store:
        """Open an existing database to change it without its campaign file (a command
        such as `exclude-worker`); its schema must be this cornerfarm's."""
        return cls(opening.for_maintenance(path), Path(path))

    def _upgrade(self, campaign: Campaign) -> None:
        """Refuse a database of a newer cornerfarm; upgrade one of an older schema."""
        raw = self.meta("schema") or "1"
        found = int(raw) if raw.isdigit() else -1
        if found == SCHEMA_VERSION:
            return
        if not 1 <= found < SCHEMA_VERSION:
            raise StoreError(
                f"{self.path} has database schema {raw!r}; this cornerfarm reads schemas 1 to "
                f"{SCHEMA_VERSION}: open it with the cornerfarm that wrote it"
            )
        with self.transaction():
            for step in upgrade(self.conn, found):
                log.warning("store: %s: upgraded, %s", self.path, step)
            if self.meta("fingerprint_body") is None:
                write_fingerprint(self.conn, campaign)
                log.warning(
                    "store: %s: upgraded, the campaign's full fingerprint stored", self.path
                )
        self.jobs.recount()

    def close(self) -> None:
        self.conn.close()

    def _initialise(self, campaign: Campaign) -> None:
        with self.transaction():
            write_campaign(self.conn, campaign, created=time.time())

    @contextmanager
    def savepoint(self) -> Iterator[None]:
        """One event's writes inside the batch's transaction: undone alone if it fails."""
        try:
            with sqlite.savepoint(self.conn):
                yield
        except BaseException:
            self.jobs.recount()  # the counts followed writes that were rolled back
            raise

    @contextmanager
    def transaction(self) -> Iterator[None]:
        """One durable commit for everything inside (group commit of many folds)."""
        try:
            with sqlite.transaction(self.conn, immediate=True):
                yield
        except BaseException:
            self.jobs.recount()  # the counts followed writes that were rolled back
            raise

    # -- meta ------------------------------------------------------------------------
    def meta(self, key: str) -> str | None:
        row = self.conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        set_meta(self.conn, key, value)

    def clear_meta(self, key: str) -> None:
        self.conn.execute("DELETE FROM meta WHERE key = ?", (key,))

    # -- folding ------------------------------------------------------------------
    def fold(
        self,
        job: JobRow,
        n: int,
        k: int,
        outcomes: dict[str, int],
        worker: str,
        provenance: dict[str, Any] | str,
        now: float,
    ) -> None:
        """Record one job's result in the ledger and its posterior, exactly once.
        `provenance` may come already as its JSON text."""
        self.conn.execute(
            "INSERT INTO ledger VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 0)",
            (
                job.job_id,
                job.attempt,
                job.cluster,
                job.formation,
                job.opponent,
                n,
                k,
                json.dumps(outcomes),
                worker,
                provenance if isinstance(provenance, str) else json.dumps(provenance),
                now,
            ),
        )
        self.conn.execute(
            "UPDATE posteriors SET games = games + 1, n = n + ?, k = k + ?"
            " WHERE cluster = ? AND formation = ?",
            (n, k, job.cluster, job.formation),
        )
        self.jobs.mark_done(job, now)

    # -- posteriors and decisions ----------------------------------------------------
    def posteriors(self, cluster: str | None = None) -> dict[tuple[str, str], tuple[int, int, int]]:
        sql = (
            "SELECT p.cluster, p.formation, p.games, p.n, p.k FROM posteriors p"
            " JOIN formations f ON f.name = p.formation"
        )
        rows = (
            self.conn.execute(sql + " WHERE p.cluster = ? ORDER BY f.position", (cluster,))
            if cluster is not None
            else self.conn.execute(sql + " ORDER BY f.position")
        )
        return {(c, f): (g, n, k) for c, f, g, n, k in rows}

    def prior(self) -> tuple[float, float]:
        """The campaign's Beta prior (the default for a database from before it was kept)."""
        raw = self.meta("prior")
        a, b = json.loads(raw) if raw else DEFAULT_PRIOR
        return float(a), float(b)

    def beta_posteriors(
        self, cluster: str | None = None, mass: float | None = None
    ) -> dict[tuple[str, str], BetaPosterior]:
        """(cluster, formation) -> its posterior under the campaign's prior, HDIs of the
        campaign's mass (or `mass`): what the table, the progress and the plots show."""
        return self._beta(self.posteriors(cluster), mass)

    def team_posteriors(
        self, mass: float | None = None
    ) -> dict[tuple[str, str, str], BetaPosterior]:
        """(cluster, opponent, formation) -> the posterior of that team's own games."""
        return self._beta(self.per_team_sums(), mass)

    def _beta(
        self, counts: dict[Key, tuple[int, int, int]], mass: float | None
    ) -> dict[Key, BetaPosterior]:
        from cornerfarm.common.stats.beta import BetaPosterior  # scipy, for the HDI

        mass = float(self.meta("mass") or DEFAULT_MASS) if mass is None else mass
        prior = self.prior()
        return {key: BetaPosterior.of(prior, g, n, k, mass) for key, (g, n, k) in counts.items()}

    def series(self, cluster: str) -> dict[str, tuple[tuple[int, int], ...]]:
        """formation -> the (n, k) of its games in issue order, up to the first one not
        yet folded; games that failed for good, were cancelled or excluded are left out
        (what the odds rule pairs: `odds.odds_threshold`)."""
        rows = self.conn.execute(
            "SELECT j.formation, j.state, l.n, l.k, l.excluded FROM jobs j"
            " LEFT JOIN ledger l ON l.job_id = j.job_id WHERE j.cluster = ? ORDER BY j.seq",
            (cluster,),
        )
        games: dict[str, list[tuple[int, int]]] = {}
        open_: set[str] = set()
        for formation, state, n, k, excluded in rows:
            got = games.setdefault(formation, [])
            if formation in open_:
                continue
            if state == JobState.DONE and n is not None and not excluded:
                got.append((int(n), int(k)))
            elif state in (JobState.QUEUED, JobState.LEASED):
                open_.add(formation)
        return {f: tuple(g) for f, g in games.items()}

    def ledger_sums(self) -> dict[tuple[str, str], tuple[int, int, int]]:
        rows = self.conn.execute(
            "SELECT cluster, formation, COUNT(*), SUM(n), SUM(k) FROM ledger"
            " WHERE excluded = 0 GROUP BY cluster, formation"
        )
        return {(c, f): (g, n, k) for c, f, g, n, k in rows}

    def worker_sums(self) -> dict[str, tuple[int, int]]:
        """Worker -> (its results folded, their set plays; excluded ones too: they were
        played and folded before they were taken out)."""
        rows = self.conn.execute("SELECT worker, COUNT(*), SUM(n) FROM ledger GROUP BY worker")
        return {w: (g, n or 0) for w, g, n in rows}

    def ledger(self) -> list[LedgerEntry]:
        rows = self.conn.execute(
            "SELECT job_id, attempt, cluster, formation, opponent, n, k, outcomes, worker,"
            " provenance, excluded FROM ledger ORDER BY job_id"
        )
        return [
            LedgerEntry(
                *r[:7],
                json.loads(r[7]),
                r[8],
                json.loads(r[9]),
                bool(r[10]),  # type: ignore[misc]
            )
            for r in rows
        ]

    def per_team_sums(self) -> dict[tuple[str, str, str], tuple[int, int, int]]:
        """(cluster, opponent, formation) -> (games, n, k), straight from the ledger (its
        excluded results left out)."""
        rows = self.conn.execute(
            "SELECT cluster, opponent, formation, COUNT(*), SUM(n), SUM(k) FROM ledger"
            " WHERE excluded = 0 GROUP BY cluster, opponent, formation"
        )
        return {(c, o, f): (g, n, k) for c, o, f, g, n, k in rows}

    def decided(self, cluster: str) -> list[tuple[str, str, str, str]]:
        rows = self.conn.execute(
            "SELECT better, worse, verdict, detail FROM decided WHERE cluster = ?"
            " ORDER BY decided_at, better, worse",
            (cluster,),
        )
        return list(rows)

    def add_decided(
        self, cluster: str, decisions: Iterable[tuple[str, str, str, str]], now: float
    ) -> None:
        for better, worse, verdict, detail in decisions:
            self.conn.execute(
                "INSERT OR IGNORE INTO decided VALUES (?, ?, ?, ?, ?, ?)",
                (cluster, better, worse, verdict, detail, now),
            )

    def set_association(self, row: Association) -> None:
        self.conn.execute(
            "INSERT OR REPLACE INTO association VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                row.cluster,
                row.formation,
                row.mean,
                row.hdi[0],
                row.hdi[1],
                row.ratio,
                row.games,
                ASSOCIATION_STATUS,
                str(row.reason),
                json.dumps(list(row.ranking)),
            ),
        )

    def association(self) -> list[Association]:
        rows = self.conn.execute(
            "SELECT a.cluster, formation, mean, hdi_lo, hdi_hi, ratio, games, status, reason,"
            " ranking FROM association a ORDER BY a.cluster"
        )
        return [
            Association(
                r[0],
                r[1],
                r[2],
                (r[3], r[4]),
                r[5],
                r[6],
                AssociationReason(r[8]),
                tuple(json.loads(r[9] or "[]")),
            )
            for r in rows
        ]

    def flagged(self) -> list[tuple[str, str, str, str]]:
        return list(
            self.conn.execute(
                "SELECT cluster, formation, opponent, reason FROM flagged ORDER BY cluster"
            )
        )

    def pairing_games(self, cluster: str) -> list[tuple[str, str, str | None, int, int]]:
        """The cluster's games in issue order, as the odd-worker check reads them:
        (formation, opponent, worker, n, k) for a folded one, worker None for one still
        queued or leased; games that failed, were cancelled or excluded are left out."""
        rows = self.conn.execute(
            "SELECT j.formation, j.opponent, j.state, l.worker, l.n, l.k, l.excluded FROM jobs j"
            " LEFT JOIN ledger l ON l.job_id = j.job_id WHERE j.cluster = ? ORDER BY j.seq",
            (cluster,),
        )
        out: list[tuple[str, str, str | None, int, int]] = []
        for formation, opponent, state, worker, n, k, excluded in rows:
            if state == JobState.DONE and n is not None and not excluded:
                out.append((formation, opponent, worker, int(n), int(k)))
            elif state in LIVE_STATES:
                out.append((formation, opponent, None, 0, 0))
        return out

    # -- excluded workers ------------------------------------------------------------
    def workers_with_results(self) -> list[str]:
        rows = self.conn.execute("SELECT DISTINCT worker FROM ledger ORDER BY worker")
        return [worker for (worker,) in rows]

    def excluded_workers(self) -> dict[str, str]:
        """worker -> why its results are out of the posteriors (and it gets no games)."""
        rows = self.conn.execute("SELECT worker, reason FROM excluded_workers ORDER BY worker")
        return dict(rows)

    def exclude_worker(self, worker: str, reason: str, now: float) -> tuple[int, list[str], int]:
        """Take `worker`'s folded results out of the posteriors (they stay in the ledger,
        marked excluded), forget the decisions and associations of the clusters they
        were in (the planner decides them again from what is left) and the pins they
        set. (results excluded, clusters to decide again, pins forgotten)."""
        clusters = [
            c
            for (c,) in self.conn.execute(
                "SELECT DISTINCT cluster FROM ledger WHERE worker = ? AND excluded = 0"
                " ORDER BY cluster",
                (worker,),
            )
        ]
        games = self.conn.execute(
            "UPDATE ledger SET excluded = 1 WHERE worker = ? AND excluded = 0", (worker,)
        ).rowcount
        self.conn.execute("UPDATE posteriors SET games = 0, n = 0, k = 0")
        for (cluster, formation), (g, n, k) in self.ledger_sums().items():
            self.conn.execute(
                "UPDATE posteriors SET games = ?, n = ?, k = ? WHERE cluster = ? AND formation = ?",
                (g, n, k, cluster, formation),
            )
        for cluster in clusters:
            self.conn.execute("DELETE FROM decided WHERE cluster = ?", (cluster,))
            self.conn.execute("DELETE FROM association WHERE cluster = ?", (cluster,))
        forgotten = self.pins.forget_learnt_from(worker)
        self.conn.execute(  # excluded again (results folded since): its first reason stays
            "INSERT INTO excluded_workers VALUES (?, ?, ?, ?) ON CONFLICT (worker)"
            " DO UPDATE SET games = games + excluded.games",
            (worker, games, reason, now),
        )
        return games, clusters, forgotten

    # -- rejections ------------------------------------------------------------------
    def add_rejections(self, rows: Iterable[tuple[float, str, str, int]]) -> None:
        """(at, key, reason, count) rows: a refusal kept whole, or a summary of many."""
        self.conn.executemany(
            "INSERT INTO rejections (at, key, reason, count) VALUES (?, ?, ?, ?)", rows
        )

    def rejection_count(self) -> int:
        """Messages refused, summaries included."""
        return int(
            self.conn.execute("SELECT COALESCE(SUM(count), 0) FROM rejections").fetchone()[0]
        )

    # -- reading -----------------------------------------------------------------------
    @contextmanager
    def snapshot(self) -> Iterator[None]:
        """Reads inside see one state of every table (a read transaction under WAL): a
        coordinator folding meanwhile commits either before or after it."""
        self.conn.execute("BEGIN")
        try:
            yield
        finally:
            self.conn.execute("ROLLBACK")
